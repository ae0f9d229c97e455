"""How far along the Hard Maze's one way round to the goal a position lies, for reports (training never uses it).

Straight-line distance misleads in this maze: Trap 2 lies 39 units from the
goal but on the first stretch of the way. `region` counts the walls passed
instead, from the geometry of tests/data/hard_maze.json:
0 west of the centre wall (the start, Trap 2), 1 east of it below the middle
corridor, 2 in the middle corridor, 3 north of it, 4 the top corridor or the
goal's room, 5 the goal.
"""

from __future__ import annotations

import numpy as np

from deepga_cli.envs.maze.geometry import GOAL, GOAL_RADIUS, WALLS

REGIONS = ("west (start, Trap 2)", "bottom right", "middle corridor", "north of it", "top corridor", "goal")

# The walls that bound the stretches, as WALLS has them (x, y per end).
_GOAL_ROOM_FLOOR = WALLS[2]  # (4, 49) - (57, 53): under the goal, over Trap 2
_CENTRE = WALLS[7]  # x = 56 from y = 54 to 157
_LOWER_DIAGONAL = WALLS[8]  # (57, 106) - (158, 162): the middle corridor's floor
_UPPER_DIAGONAL = WALLS[11]  # (192, 146) - (87, 91): its ceiling
_SLANT = WALLS[12]  # (56, 55) - (133, 30): the top corridor's floor


def _wall_y(x: np.ndarray, wall: np.ndarray) -> np.ndarray:
    """y of a wall segment at x (x clipped to the segment's x-range)."""
    (x0, y0), (x1, y1) = sorted(wall.tolist())
    return y0 + (np.clip(x, x0, x1) - x0) * (y1 - y0) / (x1 - x0)


def region(x, y) -> np.ndarray:
    """int64 index into `REGIONS` of each position (x, y): the walls passed on the way round, not straight-line distance."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    east = x > _CENTRE[0, 0]
    top = np.where(east, y < _wall_y(x, _SLANT), y < _wall_y(x, _GOAL_ROOM_FLOOR))
    end_x, end_y = min(_UPPER_DIAGONAL.tolist())  # its west end (87, 91): past it the way turns north
    ceiling = np.where(x < end_x, end_y, _wall_y(x, _UPPER_DIAGONAL))
    north = east & ~top & (y < ceiling)
    corridor = east & ~top & ~north & (x <= _LOWER_DIAGONAL[:, 0].max()) & (y < _wall_y(x, _LOWER_DIAGONAL))
    goal = np.hypot(x - GOAL[0], y - GOAL[1]) < GOAL_RADIUS
    return np.select([goal, top, north, corridor, east], [5, 4, 3, 2, 1], 0).astype(np.int64)
