"""The Hard Maze's geometry as data (Lehman & Stanley 2011; Such et al. 2018, Sec. 4.3): walls, start, goal.

Copied from tests/data/hard_maze.json (tests/test_envs_maze.py checks
the copy). Coordinates are maze units, x to the right, y DOWNWARD (as in the
original file); a heading of 0 degrees faces +x, 90 faces +y (down on the
picture). A leaf: the dynamics, the frames, the renderer and the route
regions all read it, and it reads none of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WALLS = np.array([
    [[41, 5], [3, 8]], [[3, 8], [4, 49]], [[4, 49], [57, 53]], [[4, 49], [7, 202]],
    [[7, 202], [195, 198]], [[195, 198], [186, 8]], [[186, 8], [39, 5]], [[56, 54], [56, 157]],
    [[57, 106], [158, 162]], [[77, 201], [108, 164]], [[6, 80], [33, 121]], [[192, 146], [87, 91]],
    [[56, 55], [133, 30]],
], dtype=np.float64)  # (13, 2, 2): segment k runs from WALLS[k, 0] to WALLS[k, 1], (x, y)
WALLS.flags.writeable = False
EXTENT = ((0.0, 200.0), (0.0, 210.0))  # (x range, y range)
START = (36.0, 184.0)
START_HEADING = 0.0  # degrees: facing +x, "facing right" (paper Fig. 3)
GOAL = (31.0, 20.0)
GOAL_RADIUS = 10.0  # within this of the goal counts as solved (reported, never ends an episode)
ROBOT_RADIUS = 8.0


@dataclass(frozen=True)
class MazeGeometry:
    """The maze as data, for plots: everything in maze units, y downward."""

    walls: tuple  # ((x0, y0), (x1, y1)) per wall segment
    start: tuple[float, float]
    start_heading: float  # degrees, 0 = +x
    goal: tuple[float, float]
    goal_radius: float
    robot_radius: float
    extent: tuple  # ((x_min, x_max), (y_min, y_max))


def geometry() -> MazeGeometry:
    """Walls, start, goal and extent of the Hard Maze."""
    walls = tuple(tuple(tuple(float(v) for v in p) for p in w) for w in WALLS)
    return MazeGeometry(walls, START, START_HEADING, GOAL, GOAL_RADIUS, ROBOT_RADIUS, EXTENT)

