"""The Hard Maze's dynamics and sensors, vectorised over robots (see deepga_cli/envs/maze/__init__.py).

Pure functions of float64 state arrays (k, 5), columns X, Y, HEADING, SPEED,
ANG_VEL; nothing draws at random.
"""

from __future__ import annotations

import numpy as np

from deepga_cli.envs.maze.geometry import GOAL, ROBOT_RADIUS, START, START_HEADING, WALLS

MAX_ACCEL = 0.2  # per step, for speed (units/step) and angular velocity (degrees/step) alike
MAX_RATE = 3.0  # |speed| and |angular velocity| never exceed this
RANGEFINDER_ANGLES = np.array([-90.0, -45.0, 0.0, 45.0, 90.0, 180.0])  # degrees from the heading
RANGEFINDER_RANGE = 100.0
N_SENSORS = 1 + RANGEFINDER_ANGLES.size + 4  # bias, rangefinders, radar slices

X, Y, HEADING, SPEED, ANG_VEL = range(5)  # columns of a state array (k, 5), float64

_A, _E = WALLS[:, 0], WALLS[:, 1] - WALLS[:, 0]  # segment starts and direction vectors, (13, 2)
_E2 = (_E**2).sum(axis=1)
_AXE = _A[:, 0] * _E[:, 1] - _A[:, 1] * _E[:, 0]  # cross(a, e) per wall


def start_state(n: int) -> np.ndarray:
    """float64 (n, 5): n robots at the start, at rest."""
    state = np.zeros((n, 5), dtype=np.float64)
    state[:, X], state[:, Y], state[:, HEADING] = START[0], START[1], START_HEADING
    return state


def wall_distance(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """float64 (k,): distance from each point to the nearest wall segment."""
    qx, qy = x[:, None] - _A[:, 0], y[:, None] - _A[:, 1]
    u = np.clip((qx * _E[:, 0] + qy * _E[:, 1]) / _E2, 0.0, 1.0)
    return np.sqrt(((qx - u * _E[:, 0]) ** 2 + (qy - u * _E[:, 1]) ** 2).min(axis=1))


def move(state: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """One step of the original's dynamics for k robots: the new state (k, 5) (pure; see the module docstring).

    Args:
        state: float64 (k, 5), columns X, Y, HEADING, SPEED, ANG_VEL.
        actions: (k, 2), the raw network outputs (a1 turns, a2 drives).
    """
    o = np.clip(np.asarray(actions, np.float64) + 0.5, 0.0, 1.0)
    targets = (o - 0.5) * 6.0  # columns: angular velocity, speed
    rates = state[:, [ANG_VEL, SPEED]]
    rates = np.clip(np.clip(targets, rates - MAX_ACCEL, rates + MAX_ACCEL), -MAX_RATE, MAX_RATE)
    ang_vel, speed = rates[:, 0], rates[:, 1]
    rad = np.radians(state[:, HEADING])  # the heading before this step's turn
    nx, ny = state[:, X] + speed * np.cos(rad), state[:, Y] + speed * np.sin(rad)
    heading = np.mod(state[:, HEADING] + ang_vel, 360.0)
    heading[heading >= 360.0] = 0.0  # mod of a tiny negative rounds up to 360.0
    free = wall_distance(nx, ny) >= ROBOT_RADIUS
    out = np.empty_like(state)
    out[:, X] = np.where(free, nx, state[:, X])
    out[:, Y] = np.where(free, ny, state[:, Y])
    out[:, HEADING], out[:, SPEED], out[:, ANG_VEL] = heading, speed, ang_vel
    return out


def goal_distance(state: np.ndarray) -> np.ndarray:
    """float64 (k,): Euclidean distance from each robot to the goal."""
    return np.hypot(state[:, X] - GOAL[0], state[:, Y] - GOAL[1])


def rangefinders(state: np.ndarray) -> np.ndarray:
    """float64 (k, 6): distance to the nearest wall along each ray, / 100, 1.0 if none within range."""
    x, y = state[:, X, None], state[:, Y, None]
    ang = np.radians(state[:, HEADING, None] + RANGEFINDER_ANGLES)[:, :, None]  # (k, 6, 1)
    dx, dy = RANGEFINDER_RANGE * np.cos(ang), RANGEFINDER_RANGE * np.sin(ang)
    # ray p + t d meets wall a + u e where t = cross(a - p, e) / cross(d, e), u = cross(a - p, d) / cross(d, e)
    num_t = (_AXE - (x * _E[:, 1] - y * _E[:, 0]))[:, None, :]  # (k, 1, 13)
    qx, qy = (_A[:, 0] - x)[:, None, :], (_A[:, 1] - y)[:, None, :]
    denom = dx * _E[:, 1] - dy * _E[:, 0]  # (k, 6, 13); 0 for a parallel wall: t, u become inf or nan and never hit
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num_t / denom  # along the ray, as a fraction of the range
        u = (qx * dy - qy * dx) / denom  # along the wall
    hit = (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    return np.where(hit, t, 1.0).min(axis=2)


def radar(state: np.ndarray) -> np.ndarray:
    """float64 (k, 4): one-hot slice of the goal's direction relative to the heading (front, +90, back, -90)."""
    bearing = np.degrees(np.arctan2(GOAL[1] - state[:, Y], GOAL[0] - state[:, X])) - state[:, HEADING]
    slot = np.floor(np.mod(bearing + 45.0, 360.0) / 90.0).astype(np.int64) % 4  # % 4: a rounded-up 360 is front
    return (slot[:, None] == np.arange(4)).astype(np.float64)


def sensors(state: np.ndarray) -> np.ndarray:
    """float32 (k, 11): bias, rangefinders, radar: the "HardMaze" observation."""
    bias = np.ones((len(state), 1))
    return np.concatenate([bias, rangefinders(state), radar(state)], axis=1).astype(np.float32)

