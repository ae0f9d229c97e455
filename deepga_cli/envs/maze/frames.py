"""The Image Hard Maze's observations for many slots at once, and where they differ from the bare maze.

Each slot's observation is 4 stacked 84x84 frames (`render.ObsPainter`):
channel 3 the newest, channel 0 the oldest, and after a reset three zero
frames below the first one. A pixel's 4 frames are the 4 bytes of one
little-endian uint32, oldest lowest: pushing a frame is one shift and one or
per pixel, and the bytes are already the net's NHWC layout.

Every frame is the static maze (walls, goal) with the robot's disk drawn over
it, so an observation equals `FrameStacks.background` (the maze in all 4
channels) but for the robot's pixels of each drawn frame and, in a zero frame,
the maze's lit pixels. `foreground` gives rectangles that hold those pixels: a
forward can take the background's response and recompute only what the
rectangles touch (`deepga_cli.policies.sparse`), instead of all 28,224 bytes.
"""

from __future__ import annotations

import numpy as np

from deepga_cli.envs.maze.render import ROBOT_VALUE, ObsPainter

OBS_CHANNELS = 4
_PIXEL_STACK = np.dtype("<u4")  # one pixel's 4 stacked frames, byte k = frame k (0 oldest), little-endian everywhere
_BELOW_TOP = _PIXEL_STACK.type(0x00FF_FFFF)  # the 3 older frames of a pixel stack


class FrameStacks:
    """The 4-frame image stacks of `n_slots` robots, drawn from their positions.

    Example:
        >>> frames = FrameStacks(2)
        >>> frames.draw(np.array([0, 1]), np.array([36.0, 36.0]), np.array([184.0, 184.0]), first=True)
        >>> frames.observations(np.array([0, 1])).shape
        (2, 84, 84, 4)
    """

    def __init__(self, n_slots: int):
        self._painter = ObsPainter()
        static = self._painter.static
        self.shape = static.shape + (OBS_CHANNELS,)
        self._static_top = static.astype(_PIXEL_STACK) << 24  # the maze as the newest frame
        self._robot_top = _PIXEL_STACK.type(ROBOT_VALUE) << 24
        self._buf = np.zeros((n_slots,) + static.shape, dtype=_PIXEL_STACK)
        self._pos = np.full((n_slots, OBS_CHANNELS, 2), np.nan)  # robot (x, y) drawn in each channel; NaN: a zero frame
        background = np.repeat(static[:, :, None], OBS_CHANNELS, axis=2)
        background.flags.writeable = False
        self.background = background  # uint8 (84, 84, 4): what every observation equals but for `foreground`
        self._lit = np.nonzero(static)  # (rows, cols) of the maze's lit pixels: where a zero frame differs

    def draw(self, idx: np.ndarray, x: np.ndarray, y: np.ndarray, first: bool) -> None:
        """Push the frame of the robots at (x[i], y[i]) onto the stacks of slots idx[i]; `first` starts them afresh."""
        # In place on the whole buffer when every slot moves (the usual step), so no temporary frames are made.
        whole = idx.size == self._buf.shape[0] and bool((idx[1:] > idx[:-1]).all())  # every slot, in order
        buf = self._buf if whole else self._buf[idx]
        if first:
            buf[...] = self._static_top
            self._pos[idx] = np.nan
        else:
            buf >>= 8  # the oldest frame drops out
            buf |= self._static_top
            self._pos[idx, :-1] = self._pos[idx, 1:]
        self._pos[idx, -1, 0], self._pos[idx, -1, 1] = x, y
        pixels = self._painter.robot_pixels(x, y)
        buf[pixels] = (buf[pixels] & _BELOW_TOP) | self._robot_top
        if not whole:
            self._buf[idx] = buf

    def observations(self, idx: np.ndarray | None = None) -> np.ndarray:
        """uint8 (k, 84, 84, 4), a fresh C-contiguous array: the stacks of slots `idx` (all when None)."""
        buf = self._buf.copy() if idx is None else self._buf[idx]
        return buf.view(np.uint8).reshape(buf.shape + (OBS_CHANNELS,))

    def foreground(self, idx) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Where the observations of slots `idx` may differ from `background`: rectangles (i, top, left, bottom, right).

        Pixel rows [top[j], bottom[j]) and columns [left[j], right[j]) of
        observation idx[i[j]], all 4 channels: outside the union of its
        rectangles an observation equals the background exactly. One per
        drawn frame (the robot's disk; 8 x 8 px at most), and one for the
        maze's lit pixels while zero frames remain after a reset. Five int64
        arrays, sorted by i.
        """
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        pos = self._pos[idx]  # (k, 4, 2)
        drawn = ~np.isnan(pos[:, :, 0])
        which, chan = np.nonzero(drawn)  # one robot disk per drawn frame
        top, left, bottom, right = self._painter.robot_box(pos[which, chan, 0], pos[which, chan, 1])
        blank = np.flatnonzero(~drawn.all(axis=1))  # slots with a zero frame: the whole maze may differ
        lit_r, lit_c = self._lit
        box = [lit_r.min(), lit_c.min(), lit_r.max() + 1, lit_c.max() + 1]
        parts = [(which, top, left, bottom, right)] + [(blank,) + tuple(np.full(blank.size, v) for v in box)]
        i, top, left, bottom, right = (np.concatenate(a).astype(np.int64) for a in zip(*parts))
        order = np.argsort(i, kind="stable")
        return i[order], top[order], left[order], bottom[order], right[order]
