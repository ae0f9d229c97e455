"""How far along the Hard Maze's one way round to the goal a position lies, for reports (training never uses it).

Straight-line distance misleads in this maze: Trap 2 lies 39 units from the
goal but on the first stretch of the way. `region` counts the walls passed
instead, from the geometry of shared/reference/hard_maze.json:
0 west of the centre wall (the start, Trap 2), 1 east of it below the middle
corridor, 2 in the middle corridor, 3 north of it, 4 the top corridor or the
goal's room, 5 the goal.
"""

from __future__ import annotations

import numpy as np

from deepga_cli.envs.maze import GOAL, GOAL_RADIUS

REGIONS = ("west (start, Trap 2)", "bottom right", "middle corridor", "north of it", "top corridor", "goal")


def _wall_y(x: np.ndarray, a, b) -> np.ndarray:
    """y of the wall segment from a to b at x (clipped to its x-range)."""
    (x0, y0), (x1, y1) = a, b
    return y0 + (np.clip(x, x0, x1) - x0) * (y1 - y0) / (x1 - x0)


def region(x, y) -> np.ndarray:
    """int64 index into `REGIONS` of each position (x, y): the walls passed on the way round, not straight-line distance."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    east = x > 56.0  # the centre wall x = 56 runs from y = 54 to 157
    top = np.where(east, y < _wall_y(x, (56, 55), (133, 30)), y < 50.0)
    north = east & ~top & np.where(x < 87.0, y < 91.0, y < _wall_y(x, (87, 91), (192, 146)))
    corridor = east & ~top & ~north & (x <= 158.0) & (y < _wall_y(x, (57, 106), (158, 162)))
    goal = np.hypot(x - GOAL[0], y - GOAL[1]) < GOAL_RADIUS
    return np.select([goal, top, north, corridor, east], [5, 4, 3, 2, 1], 0).astype(np.int64)
