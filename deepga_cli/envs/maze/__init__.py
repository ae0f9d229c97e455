"""The Hard Maze of Lehman & Stanley 2011, and its image version (Such et al. 2018, Sec. 4.3 and SI).

A wheeled robot (radius 8) starts bottom left facing right and must reach the
goal top left within 400 steps; reward-driven search is lured into Trap 2,
the dead end closest to the goal as the crow flies. The geometry and the
dynamics are those of tests/data/hard_maze.json (in `geometry`; a test
checks the copy). Coordinates are maze units, x to the right, y DOWNWARD (as
in the original file); a heading of 0 degrees faces +x, 90 faces +y (down on
the picture), so a positive turn is clockwise on the picture.

Dynamics, one step = one frame, float64 state, no randomness at all:
  o = clip(a + 0.5, 0, 1) for the two raw outputs a = (a1, a2);
  targets: angular velocity (o1 - 0.5) * 6 degrees/step, speed (o2 - 0.5) * 6 units/step;
  each moves toward its target by at most 0.2, then is clipped to [-3, 3];
  velocity = speed * (cos, sin)(heading), with the heading before this step's turn;
  heading += angular velocity, wrapped to [0, 360);
  the candidate position is taken unless a wall segment lies closer than 8
  (point-segment distance) to it; then the robot stays put (the turn still applies).
So a = (0, 0) keeps the robot at rest, and a in [-0.5, 0.5]^2 spans every
command: the Gymnasium envs declare that Box; larger values are accepted and clipped.

Observations:
  - "HardMaze" (the original's sensors), float32 (11,): [bias 1.0,
    6 rangefinders, 4 radar slices]. Rangefinders at -90, -45, 0, 45, 90, 180
    degrees from the heading (positive = clockwise on the picture, so -90 is
    the robot's left as drawn), range 100: value = distance along the ray to
    the nearest wall crossed / 100, 1.0 when none is within range. Radar: the
    goal's direction relative to the heading, in [0, 360) measured the same
    way, lights exactly one of the slices [315, 45) "front", [45, 135),
    [135, 225) "back", [225, 315). The original called [45, 135) "left": that
    is the left of a y-up reading; on the picture (y down) it is the robot's
    right. The order above is the original's, so is the input layout.
  - "ImageHardMaze", uint8 (84, 84, 4): bird's-eye frames drawn by
    `render.ObsPainter` (background 0, goal 128, walls 255, robot 200;
    see that module), channel 3 the newest, channel 0 the oldest; after a
    reset three zero frames and the first frame, as for Atari. The stacks
    are kept by `frames.FrameStacks`; `MazeSlots.background` and
    `foreground` say where a frame may differ from the bare maze (the
    runner's forward recomputes only there, `deepga_cli.policies.sparse`).

Rewards, by profile: "final-distance" (default, the paper's fitness): 0 on
every step but the last, which pays minus the distance from the final
position to the goal; "per-step" (the paper's DQN/A2C variant): each step pays
d_{t-1} - d_t, summing to d_0 - d_final. An episode lasts exactly 400 steps
(`max_frames` may cap it shorter); reaching the goal does not end it.
Reset seeds are accepted, checked and ignored: every episode is the same start.

Behaviour (novelty search): the final (x, y) of an episode (`MazeSlots.behaviors`).

The parts, each a module: `geometry` (the walls, start and goal: a leaf),
`dynamics` (motion and sensors), `render` (the pictures), `frames` (the image
observation stacks), `slots` (`MazeSlots`), `gym_env` (the Gymnasium envs,
registered on import) and `route` (how far along the way a position lies,
for reports).
"""

from __future__ import annotations

from deepga_cli.envs.base import EnvInfo, EnvSpec, check_int
from deepga_cli.envs.maze import gym_env
from deepga_cli.envs.maze.dynamics import (
    ANG_VEL, HEADING, MAX_ACCEL, MAX_RATE, N_SENSORS, RANGEFINDER_ANGLES, RANGEFINDER_RANGE, SPEED, X, Y, goal_distance,
    move, radar, rangefinders, sensors, start_state, wall_distance,
)
from deepga_cli.envs.maze.geometry import (
    EXTENT, GOAL, GOAL_RADIUS, ROBOT_RADIUS, START, START_HEADING, WALLS, MazeGeometry, geometry,
)
from deepga_cli.envs.maze.gym_env import HardMazeEnv, ImageHardMazeEnv
from deepga_cli.envs.maze.render import OBS_SIZE
from deepga_cli.envs.maze.slots import (
    DEFAULT_MAX_FRAMES, DEFAULT_PROFILE, EPISODE_STEPS, GAMES, PROFILES, MazeSlots, check_maze_actions,
)
from deepga_cli.errors import EnvError, UnknownNameError

__all__ = [
    "ANG_VEL", "DEFAULT_MAX_FRAMES", "DEFAULT_PROFILE", "EPISODE_STEPS", "EXTENT", "GAMES", "GOAL", "GOAL_RADIUS",
    "HEADING", "MAX_ACCEL", "MAX_RATE", "N_SENSORS", "OBS_SIZE", "PROFILES", "RANGEFINDER_ANGLES", "RANGEFINDER_RANGE",
    "ROBOT_RADIUS", "SPEED", "START", "START_HEADING", "WALLS", "X", "Y", "HardMazeEnv", "ImageHardMazeEnv",
    "MazeGeometry", "MazeSlots", "check_maze_actions", "env_info", "geometry", "goal_distance", "make_slots", "move",
    "radar", "rangefinders", "sensors", "start_state", "wall_distance",
]


def _check_spec(spec: EnvSpec) -> None:
    if spec.game not in GAMES.values():
        raise EnvError(f"env {spec.id!r}: {spec.game!r} is not a Hard Maze game; choose one of {sorted(GAMES.values())}")
    if spec.profile not in PROFILES:
        raise UnknownNameError(
            f"profile {spec.profile!r} of {spec.id!r} is not a Hard Maze profile; choose one of {list(PROFILES)}")


def env_info(spec: EnvSpec) -> EnvInfo:
    """Observation shape and outputs of a Hard Maze `spec`: two continuous outputs, a 2-number behaviour."""
    _check_spec(spec)
    if spec.game == "image-hard-maze":
        return EnvInfo((OBS_SIZE, OBS_SIZE, 4), "uint8", 2, "continuous", bc_dim=MazeSlots.bc_dim)
    return EnvInfo((N_SENSORS,), "float32", 2, "continuous", bc_dim=MazeSlots.bc_dim)


def make_slots(spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1) -> MazeSlots:
    """The family hook `deepga_cli.envs.make_slots` calls for Hard Maze specs (`num_threads`: checked, unused)."""
    _check_spec(spec)
    check_int("num_threads", num_threads, 1, 1024)
    return MazeSlots(spec.game, n_slots, max_frames, spec.profile, spec.id)


gym_env.register()
