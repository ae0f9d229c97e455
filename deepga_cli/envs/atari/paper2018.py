"""Atari profile "paper-2018": the observation pipeline the paper's authors played their genomes with.

Such et al. 2018 (Sec. 4.1) used DQN-style preprocessing; the exact pipeline
of their released code is written down in
``docs/published-genomes.md`` ("How those agents were played"),
and this module reproduces it on ``ale_py.ALEInterface`` directly, one
interface per slot, so that a published seed list plays as it did for them:

  - ALE with ``repeat_action_probability = 0``, ``random_seed = 0``, the
    game's minimal action set;
  - an agent step repeats its action for 4 emulator frames, summing the
    UNCLIPPED rewards, stopping early at game over or at the frame cap;
  - observation: the previous and the current emulator frame (the last two
    frames emulated), each palette -> RGB (``getScreenRGB``) -> grey
    ``0.299 R + 0.587 G + 0.114 B`` on RGB / 255 in float32, their pixel-wise
    max, resized to 84x84 bilinearly with align-corners semantics (TensorFlow's
    ``resize_bilinear(align_corners=True)``: corner pixels map to corner
    pixels), kept as float32 in [0, 1];
  - frame stack of 4 floats, channel 3 the newest; after a reset three zero
    frames and the first frame;
  - reset: ``reset_game``, then 1..30 NOOP emulator frames (uniform, drawn
    from the episode seed with ``numpy.random.default_rng(seed)``), then, if
    action 1 of the minimal set is FIRE, one agent step of action 1 and one
    of action 2 (4 frames each);
  - an episode ends at game over (a lost life does not end it) or when the
    frames since the end of the reset reach the cap.

Frames (docs/design.md, invariant 6): `step` reports per slot the emulator frames
since the previous report; an episode's first step also carries its reset's
frames (NOOPs and FIRE steps), so summing over its steps gives its total.
The only randomness is the NOOP count, so an episode depends only on its
seed and its actions, never on its slot or on what the slot played before.

This is a plain Python loop over slots: exact first, ~2-3x slower per frame
than the C++ vector env of profile "deepga-v1" (`deepga_cli.envs.atari`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from deepga_cli.envs.atari.ale import new_interface, rom_path
from deepga_cli.envs.atari.vector import DEFAULT_MAX_FRAMES
from deepga_cli.envs.base import EnvInfo, EnvSpec, Slots, check_actions, check_int, check_reset_args
from deepga_cli.errors import EnvError

PROFILE = "paper-2018"
FRAME_SKIP = 4  # emulator frames per agent step
OBS_SIZE = 84  # observations are OBS_SIZE x OBS_SIZE
STACK = 4  # frames per observation, channel 3 the newest
NOOP_MIN, NOOP_MAX = 1, 30  # reset plays k NOOP frames, k uniform on [1, 30]
GREY = (np.float32(0.299), np.float32(0.587), np.float32(0.114))  # R, G, B weights on RGB / 255


@dataclass(frozen=True)
class ResetRecord:
    """What the latest reset of a slot did (for tests and inspection)."""

    noops: int  # NOOP emulator frames played (1..30)
    fire_steps: int  # agent steps of the FIRE reset (0 or 2)
    frames: int  # every emulator frame of the reset: noops + 4 per FIRE step (fewer at game over)


def new_ale(game: str, env_id: str | None = None):
    """An ALEInterface set up as the paper's code did: no sticky actions, seed 0, ROM loaded."""
    # frame_skip 1: we repeat actions ourselves, frame by frame
    return new_interface(rom_path(game, env_id or game), repeat_action_probability=0.0, random_seed=0, frame_skip=1)


@cache
def action_names(game: str) -> tuple[str, ...]:
    """Names of the game's minimal action set (loads the ROM once)."""
    return tuple(a.name for a in new_ale(game).getMinimalActionSet())


def env_info(spec: EnvSpec) -> EnvInfo:
    """Observation shape and action set of a paper-2018 Atari `spec`."""
    names = action_names(spec.game)
    return EnvInfo((OBS_SIZE, OBS_SIZE, STACK), "float32", len(names), "argmax", names)


# --- the image pipeline -------------------------------------------------------


def grey(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W) float32 ``0.299 R + 0.587 G + 0.114 B`` on RGB / 255."""
    x = rgb.astype(np.float32) / np.float32(255.0)
    return x[..., 0] * GREY[0] + x[..., 1] * GREY[1] + x[..., 2] * GREY[2]


@cache
def _axis(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Align-corners sample points of one axis: (lower index, upper index, float32 fraction)."""
    # TensorFlow computes scale = (in - 1) / (out - 1) and in = out_index * scale in float32.
    scale = np.float32((n_in - 1) / (n_out - 1)) if n_out > 1 else np.float32(0.0)
    pos = np.arange(n_out, dtype=np.float32) * scale
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, n_in - 1)
    return lo, hi, (pos - lo.astype(np.float32)).astype(np.float32)


def resize_align_corners(img: np.ndarray, out_h: int = OBS_SIZE, out_w: int = OBS_SIZE) -> np.ndarray:
    """Bilinear resize of a (H, W) float32 image with align-corners semantics, in float32.

    Output pixel (i, j) samples input position ``(i * (H-1)/(out_h-1), j * (W-1)/(out_w-1))``:
    interpolated along x first, then y (``top + (bottom - top) * dy``), as TensorFlow does.
    """
    y0, y1, dy = _axis(img.shape[0], out_h)
    x0, x1, dx = _axis(img.shape[1], out_w)
    rows0, rows1 = img[y0], img[y1]
    top = rows0[:, x0] + (rows0[:, x1] - rows0[:, x0]) * dx
    bottom = rows1[:, x0] + (rows1[:, x1] - rows1[:, x0]) * dx
    return (top + (bottom - top) * dy[:, None]).astype(np.float32, copy=False)


def frame(prev_rgb: np.ndarray, cur_rgb: np.ndarray) -> np.ndarray:
    """One observed frame: pixel max of the two greys, resized to 84x84 (float32)."""
    return resize_align_corners(np.maximum(grey(prev_rgb), grey(cur_rgb)))


# --- slots ----------------------------------------------------------------------


class _Slot:
    """One ALE and its episode state."""

    def __init__(self, game: str, env_id: str, max_frames: int):
        self.ale = new_ale(game, env_id)
        self.actions = self.ale.getMinimalActionSet()
        self.max_frames = max_frames
        h, w = self.ale.getScreenDims()
        self.prev = np.zeros((h, w, 3), np.uint8)  # the emulator frame before the latest
        self.cur = np.zeros((h, w, 3), np.uint8)  # the latest emulator frame
        self.stack = np.zeros((OBS_SIZE, OBS_SIZE, STACK), np.float32)
        self.active = False
        self.frames = 0  # frames since the end of the reset
        self.unreported = 0  # frames not yet reported by `step`
        self.reset_record = ResetRecord(0, 0, 0)

    def _emulate(self, action, n: int, capped: bool) -> tuple[float, int]:
        """Up to `n` frames of `action`, stopping at game over (and at the cap if `capped`)."""
        reward, done = 0.0, 0
        for _ in range(n):
            if self.ale.game_over() or (capped and self.frames >= self.max_frames):
                break
            reward += self.ale.act(action)
            self.prev, self.cur = self.cur, self.prev
            self.ale.getScreenRGB(self.cur)
            done += 1
            if capped:
                self.frames += 1
        return reward, done

    def _push(self) -> None:
        self.stack[..., :-1] = self.stack[..., 1:]
        self.stack[..., -1] = frame(self.prev, self.cur)

    def reset(self, seed: int) -> np.ndarray:
        self.ale.reset_game()
        self.ale.getScreenRGB(self.cur)
        self.prev[...] = self.cur
        noops = int(np.random.default_rng(seed).integers(NOOP_MIN, NOOP_MAX + 1))
        _, used = self._emulate(self.actions[0], noops, capped=False)
        fire_steps = 0
        if len(self.actions) > 2 and self.actions[1].name == "FIRE":
            for a in (1, 2):
                used += self._emulate(self.actions[a], FRAME_SKIP, capped=False)[1]
                fire_steps += 1
        self.reset_record = ResetRecord(noops, fire_steps, used)
        self.stack[...] = 0.0
        self._push()
        self.frames, self.unreported, self.active = 0, used, True
        return self.stack.copy()

    def step(self, action: int) -> tuple[float, bool, int]:
        if not self.active:
            return 0.0, False, 0
        reward, used = self._emulate(self.actions[action], FRAME_SKIP, capped=True)
        self._push()
        done = self.ale.game_over() or self.frames >= self.max_frames
        frames, self.unreported = self.unreported + used, 0
        self.active = not done
        return reward, done, frames


class PaperSlots(Slots):
    """`n_slots` paper-2018 Atari episodes stepped together (same API as `AtariSlots`).

    Args:
        spec: an Atari `EnvSpec` with profile "paper-2018".
        n_slots: episodes played side by side (one ALEInterface each).
        max_frames: episode cap in emulator frames after the reset.
        num_threads: accepted for API compatibility; the slots run in this thread.

    A slot is idle until `reset_slots` gives it an episode and again after the
    step that ends it: idle slots report reward 0, done False, frames 0.

    Example:
        >>> slots = PaperSlots(resolve_env("Breakout", profile="paper-2018"), 2, max_frames=400)
        >>> obs = slots.reset_slots(np.array([0, 1]), np.array([7, 8]))  # (2, 84, 84, 4) float32
        >>> obs, rewards, done, frames = slots.step(np.zeros(2, np.int64))
    """

    def __init__(self, spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1):
        if spec.family != "atari" or spec.profile != PROFILE:
            raise EnvError(f"PaperSlots plays Atari envs with profile {PROFILE!r}; got {spec.id!r} ({spec.profile!r})")
        self.spec, self.env_id = spec, spec.id
        self.n_slots = check_int("n_slots", n_slots, 1, 4096)
        self.max_frames = check_int("max_frames", max_frames, 1, 2**31 - 1)
        check_int("num_threads", num_threads, 1, 1024)
        self._slots = [_Slot(spec.game, spec.id, self.max_frames) for _ in range(self.n_slots)]
        self.n_actions = len(self._slots[0].actions)

    @property
    def obs_shape(self) -> tuple[int, int, int]:
        """(84, 84, 4), channel 3 the newest frame."""
        return (OBS_SIZE, OBS_SIZE, STACK)

    @property
    def obs_dtype(self):
        """float32 in [0, 1] (the policy takes them as they are)."""
        return np.dtype(np.float32)

    @property
    def active(self) -> np.ndarray:
        """Boolean mask of the slots with an episode in progress."""
        return np.array([s.active for s in self._live()], dtype=bool)

    def reset_record(self, slot: int) -> ResetRecord:
        """What the latest reset of `slot` did."""
        return self._live()[slot].reset_record

    def _live(self) -> list[_Slot]:
        self._check_open()
        return self._slots

    def reset_slots(self, slots, seeds) -> np.ndarray:
        """Start a new episode in each of `slots` with the matching seed in [0, 2**63); returns their obs."""
        live = self._live()
        slots, seeds = check_reset_args(slots, seeds, self.n_slots, seed_limit=2**63)
        if slots.size == 0:
            return np.zeros((0,) + self.obs_shape, dtype=np.float32)
        return np.stack([live[int(s)].reset(int(seed)) for s, seed in zip(slots, seeds)])

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One agent step in every slot: ``(obs float32, rewards float64, done bool, frames int64)``."""
        live = self._live()
        actions = check_actions(actions, self.n_slots, self.n_actions, self.spec.id)
        rewards = np.zeros(self.n_slots, np.float64)
        done = np.zeros(self.n_slots, bool)
        frames = np.zeros(self.n_slots, np.int64)
        for i, slot in enumerate(live):
            rewards[i], done[i], frames[i] = slot.step(int(actions[i]))
        return np.stack([s.stack for s in live]), rewards, done, frames

    def _release(self) -> None:
        """Drop the emulators."""
        self._slots = None


def make_slots(spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1) -> PaperSlots:
    """The family hook `deepga_cli.envs.make_slots` calls for paper-2018 Atari specs."""
    return PaperSlots(spec, n_slots, max_frames, num_threads)
