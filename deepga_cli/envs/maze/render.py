"""Pictures of the Hard Maze: the 84x84 observation frames of Image Hard Maze and the RGB render for videos.

Such et al. 2018 (Sec. 4.3, SI "Image Hard Maze") show the agent "a bird's-eye
view of the world ... an 84x84 pixel image" but never published the renderer;
what is drawn here, and in which intensities, is deepga's choice:

  - observation frames (`ObsPainter`), uint8 (84, 84): background 0, goal
    128 (a filled disk of the goal radius, 10 units), walls 255, robot 200
    (a filled disk of the robot radius, 8 units). The whole maze is shown at
    0.4 px per unit (its 210 units of height fill the 84 rows), centred
    horizontally (2 px of background left and right of the 200 units of
    width). Rows grow with y, as in the maze file: the goal is top left, the
    start bottom left. Walls are lit where a pixel centre lies within 0.75 px
    of a wall segment, thin lines without gaps; they and the goal are drawn
    once into a static image, the robot each frame (on top of everything). The
    heading is NOT drawn: it shows only through the motion across the 4
    stacked frames;
  - the render (`render_rgb`), uint8 (H, W, 3) at `scale` px per unit (4 by
    default: 840 x 800): white background, black walls, a green goal disk, a
    blue robot disk with a dark line from its centre to its rim along the heading.

Every function is vectorised numpy over pixels and robots; nothing draws at random.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from deepga_cli.envs.maze.geometry import EXTENT, GOAL, GOAL_RADIUS, ROBOT_RADIUS, WALLS

OBS_SIZE = 84  # side of an Image Hard Maze frame, as for Atari

BACKGROUND, GOAL_VALUE, ROBOT_VALUE, WALL_VALUE = 0, 128, 200, 255  # observation intensities
WALL_HALF_WIDTH_PX = 0.75  # a wall lights pixel centres this close to it: ~1.5 px lines, 8-connected at any angle
RGB_WALL, RGB_GOAL, RGB_ROBOT, RGB_HEADING = (0, 0, 0), (40, 170, 60), (40, 90, 220), (10, 20, 60)


@dataclass(frozen=True)
class Raster:
    """How maze units map to pixels: column = offset_x + scale * x, row = offset_y + scale * y."""

    height: int  # rows
    width: int  # columns
    scale: float  # pixels per maze unit
    offset_x: float = 0.0  # columns of margin left of x = 0
    offset_y: float = 0.0  # rows of margin above y = 0

    def to_px(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (column, row) of maze points; pixel (r, c) covers [c, c+1) x [r, r+1)."""
        return self.offset_x + self.scale * np.asarray(x, np.float64), self.offset_y + self.scale * np.asarray(y, np.float64)


def obs_raster() -> Raster:
    """The 84x84 observation raster: the maze's height fills the image, its width is centred."""
    scale = OBS_SIZE / (EXTENT[1][1] - EXTENT[1][0])  # 0.4 px per unit
    offset_x = (OBS_SIZE - scale * (EXTENT[0][1] - EXTENT[0][0])) / 2 - scale * EXTENT[0][0]
    return Raster(OBS_SIZE, OBS_SIZE, scale, offset_x, -scale * EXTENT[1][0])


def segments_mask(raster: Raster, segments: np.ndarray, half_width_px: float) -> np.ndarray:
    """bool (H, W): pixels whose centre lies within `half_width_px` of any segment ((k, 2, 2) maze units)."""
    cols, rows = np.meshgrid(np.arange(raster.width) + 0.5, np.arange(raster.height) + 0.5)
    mask = np.zeros((raster.height, raster.width), dtype=bool)
    for (ax, ay), (bx, by) in np.asarray(segments, np.float64):  # one segment at a time keeps temporaries at H x W
        (ax, bx), (ay, by) = raster.to_px([ax, bx], [ay, by])
        ex, ey = bx - ax, by - ay
        u = np.clip(((cols - ax) * ex + (rows - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        mask |= (cols - ax - u * ex) ** 2 + (rows - ay - u * ey) ** 2 <= half_width_px**2
    return mask


def disk_pixels(cx, cy, radius_px: float, height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pixels of one disk per entry i, centre (cx[i], cy[i]) px: those whose centre is inside and on the image.

    Returns (i, rows, cols), three int64 arrays with one element per pixel.
    """
    cx, cy = np.asarray(cx, np.float64), np.asarray(cy, np.float64)
    offsets = np.arange(-int(np.ceil(radius_px)) - 1, int(np.ceil(radius_px)) + 2)
    cols = np.floor(cx).astype(np.int64)[:, None] + offsets  # (k, P): a square patch around each centre
    rows = np.floor(cy).astype(np.int64)[:, None] + offsets
    inside = ((cols + 0.5 - cx[:, None]) ** 2)[:, None, :] + ((rows + 0.5 - cy[:, None]) ** 2)[:, :, None] <= radius_px**2
    inside &= ((rows >= 0) & (rows < height))[:, :, None] & ((cols >= 0) & (cols < width))[:, None, :]
    k, i, j = np.nonzero(inside)
    return k, rows[k, i], cols[k, j]


def paint_disks(images: np.ndarray, which: np.ndarray, cx: np.ndarray, cy: np.ndarray, radius_px: float, value) -> None:
    """Fill a disk per entry: in images[which[i]], centre (cx[i], cy[i]) px; pixels whose centre is inside get `value`."""
    k, rows, cols = disk_pixels(cx, cy, radius_px, *images.shape[1:3])
    images[np.asarray(which)[k], rows, cols] = value


class ObsPainter:
    """The static maze picture of the observation frames and the pixels each robot covers over it."""

    def __init__(self):
        self.raster = obs_raster()
        self.radius_px = ROBOT_RADIUS * self.raster.scale  # 3.2 px
        self.static = _static_obs(self.raster)

    def robot_pixels(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(i, rows, cols) of every pixel the robots at (x[i], y[i]) cover: where frame i gets ROBOT_VALUE."""
        cx, cy = self.raster.to_px(x, y)
        return disk_pixels(cx, cy, self.radius_px, *self.static.shape)

    def robot_box(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(top, left, bottom, right) int64: half-open pixel rectangles, on the image, holding each robot's disk."""
        cx, cy = self.raster.to_px(x, y)
        r = self.radius_px  # a pixel is covered when its centre (p + 0.5) lies within r of the disk's centre
        h, w = self.static.shape
        top = np.clip(np.ceil(cy - r - 0.5), 0, h).astype(np.int64)
        left = np.clip(np.ceil(cx - r - 0.5), 0, w).astype(np.int64)
        bottom = np.clip(np.floor(cy + r - 0.5) + 1, 0, h).astype(np.int64)
        right = np.clip(np.floor(cx + r - 0.5) + 1, 0, w).astype(np.int64)
        return top, left, np.maximum(bottom, top), np.maximum(right, left)


def _static_obs(raster: Raster) -> np.ndarray:
    """Background, goal and walls of the observation: uint8 (84, 84)."""
    image = np.full((1, raster.height, raster.width), BACKGROUND, dtype=np.uint8)
    gx, gy = raster.to_px([GOAL[0]], [GOAL[1]])
    paint_disks(image, np.array([0]), gx, gy, GOAL_RADIUS * raster.scale, GOAL_VALUE)
    image[0][segments_mask(raster, WALLS, WALL_HALF_WIDTH_PX)] = WALL_VALUE
    return image[0]


@cache
def _static_rgb(scale: int) -> np.ndarray:
    """Background, goal and walls of the render at `scale` px per unit (cached, read-only)."""
    raster = _rgb_raster(scale)
    image = np.full((1, raster.height, raster.width, 3), 255, dtype=np.uint8)
    gx, gy = raster.to_px([GOAL[0]], [GOAL[1]])
    paint_disks(image, np.array([0]), gx, gy, GOAL_RADIUS * scale, RGB_GOAL)
    image[0][segments_mask(raster, WALLS, max(1.0, 0.5 * scale))] = RGB_WALL  # walls ~1 unit thick
    image.flags.writeable = False
    return image


def _rgb_raster(scale: int) -> Raster:
    """The render raster: the maze's extent at `scale` px per unit, no margins."""
    (x0, x1), (y0, y1) = EXTENT
    return Raster(int(round((y1 - y0) * scale)), int(round((x1 - x0) * scale)), float(scale), -scale * x0, -scale * y0)


def render_rgb(x: float, y: float, heading: float, scale: int = 4) -> np.ndarray:
    """The maze with the robot at (x, y) facing `heading` degrees: uint8 (H, W, 3), H = 210 * scale, W = 200 * scale.

    Args:
        x, y: the robot's position in maze units (y grows downward).
        heading: degrees; 0 faces +x (right), 90 faces +y (down on the picture).
        scale: pixels per maze unit (an integer >= 1).

    Example:
        >>> render_rgb(36.0, 184.0, 0.0).shape
        (840, 800, 3)
    """
    image = _static_rgb(int(scale)).copy()
    raster = _rgb_raster(int(scale))
    cx, cy = raster.to_px([x], [y])
    paint_disks(image, np.array([0]), cx, cy, ROBOT_RADIUS * scale, RGB_ROBOT)
    t = np.linspace(0.0, ROBOT_RADIUS * scale, int(4 * ROBOT_RADIUS * scale) + 1)  # points every 1/4 px along the heading
    rad = np.radians(heading)
    along = np.zeros(t.size, np.int64)  # every point goes into image 0
    paint_disks(image, along, cx + t * np.cos(rad), cy + t * np.sin(rad), max(1.0, 0.4 * scale), RGB_HEADING)
    return image[0]
