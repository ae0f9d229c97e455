"""The Hard Maze of Lehman & Stanley 2011, and its image version (Such et al. 2018, Sec. 4.3 and SI).

A wheeled robot (radius 8) starts bottom left facing right and must reach the
goal top left within 400 steps; reward-driven search is lured into Trap 2,
the dead end closest to the goal as the crow flies. The geometry and the
dynamics are those of tests/data/hard_maze.json (copied below; a test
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
    `maze_render.ObsPainter` (background 0, goal 128, walls 255, robot 200;
    see that module), channel 3 the newest, channel 0 the oldest; after a
    reset three zero frames and the first frame, as for Atari. The stacks
    are kept by `maze_frames.FrameStacks`; `MazeSlots.background` and
    `foreground` say where a frame may differ from the bare maze (the
    runner's forward recomputes only there, `deepga_cli.policies.sparse`).

Rewards, by profile: "final-distance" (default, the paper's fitness): 0 on
every step but the last, which pays minus the distance from the final
position to the goal; "per-step" (the paper's DQN/A2C variant): each step pays
d_{t-1} - d_t, summing to d_0 - d_final. An episode lasts exactly 400 steps
(`max_frames` may cap it shorter); reaching the goal does not end it.
Reset seeds are accepted, checked and ignored: every episode is the same start.

Behaviour (novelty search): the final (x, y) of an episode (`MazeSlots.behaviors`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import gymnasium
import numpy as np
from gymnasium import spaces

from deepga_cli.envs.atari import _check_int, check_reset_args
from deepga_cli.errors import EnvError, UnknownNameError

if TYPE_CHECKING:
    from deepga_cli.envs.registry import EnvInfo, EnvSpec

GAMES = {"HardMaze": "hard-maze", "ImageHardMaze": "image-hard-maze"}  # short name -> game key
GYM_IDS = {"HardMaze": "deepga/HardMaze-v0", "ImageHardMaze": "deepga/ImageHardMaze-v0"}
PROFILES = ("final-distance", "per-step")
DEFAULT_PROFILE = "final-distance"
DEFAULT_MAX_FRAMES = 400  # one episode: 400 steps of one frame each

# --- geometry: tests/data/hard_maze.json ---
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
EPISODE_STEPS = 400

MAX_ACCEL = 0.2  # per step, for speed (units/step) and angular velocity (degrees/step) alike
MAX_RATE = 3.0  # |speed| and |angular velocity| never exceed this
RANGEFINDER_ANGLES = np.array([-90.0, -45.0, 0.0, 45.0, 90.0, 180.0])  # degrees from the heading
RANGEFINDER_RANGE = 100.0
N_SENSORS = 1 + RANGEFINDER_ANGLES.size + 4  # bias, rangefinders, radar slices
OBS_SIZE = 84  # side of an Image Hard Maze frame, as for Atari

X, Y, HEADING, SPEED, ANG_VEL = range(5)  # columns of a state array (k, 5), float64

_A, _E = WALLS[:, 0], WALLS[:, 1] - WALLS[:, 0]  # segment starts and direction vectors, (13, 2)
_E2 = (_E**2).sum(axis=1)
_AXE = _A[:, 0] * _E[:, 1] - _A[:, 1] * _E[:, 0]  # cross(a, e) per wall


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


def check_maze_actions(actions, n_slots: int, live: np.ndarray, env_id: str) -> np.ndarray:
    """`step`'s actions as a float64 array (n_slots, 2), or an EnvError (NaN would poison the state)."""
    actions = np.asarray(actions)
    if actions.shape != (n_slots, 2) or actions.dtype.kind not in "fiu":
        raise EnvError(
            f"step of {env_id!r} needs two real outputs per slot, shape ({n_slots}, 2);"
            f" got dtype {actions.dtype} shape {actions.shape}"
        )
    actions = actions.astype(np.float64)
    bad = ~np.isfinite(actions[live]).all(axis=1)
    if bad.any():
        raise EnvError(
            f"actions of {env_id!r} must be finite; slot(s) {np.flatnonzero(live)[bad].tolist()}"
            f" got {actions[live][bad].tolist()}"
        )
    return actions


class MazeSlots:
    """`n_slots` Hard Maze episodes stepped together; any slot can start a new episode at any time.

    Args:
        game: "hard-maze" (sensors) or "image-hard-maze" (84x84x4 images).
        n_slots: episodes played side by side.
        max_frames: cap in frames (= steps); an episode lasts min(400, max_frames).
        reward_mode: "final-distance" or "per-step" (see the module docstring).
        env_id: the name error messages use.

    No slot has an episode until `reset_slots` gives it one. An idle slot
    (ended or never started) is not simulated: it reports reward 0, done
    False, frames 0 and keeps its last observation, whatever its action.

    Example:
        >>> slots = MazeSlots("hard-maze", 2)
        >>> obs = slots.reset_slots(np.array([0, 1]), np.array([7, 8]))  # (2, 11) float32
        >>> obs, rewards, done, frames = slots.step(np.zeros((2, 2), np.float32))
    """

    n_actions = 2  # raw outputs: turn, drive
    bc_dim = 2  # behaviour: the final (x, y)

    def __init__(self, game: str, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES,
                 reward_mode: str = DEFAULT_PROFILE, env_id: str | None = None):
        if game not in GAMES.values():
            raise EnvError(f"MazeSlots plays {sorted(GAMES.values())}, not {game!r}")
        if reward_mode not in PROFILES:
            raise UnknownNameError(
                f"reward mode {reward_mode!r} of the Hard Maze is not known; choose one of {list(PROFILES)}")
        self.game, self.reward_mode = game, reward_mode
        self.env_id = env_id or game
        self.n_slots = _check_int("n_slots", n_slots, 1, 1 << 20)
        self.max_frames = _check_int("max_frames", max_frames, 1, 2**31 - 1)
        self.episode_frames = min(EPISODE_STEPS, self.max_frames)
        self._state = start_state(self.n_slots)
        self._t = np.zeros(self.n_slots, dtype=np.int64)  # steps played in the current episode
        self._dist = goal_distance(self._state)  # distance to the goal after the latest step
        self._active = np.zeros(self.n_slots, dtype=bool)
        self._closed = False
        if game == "image-hard-maze":
            from deepga_cli.envs.maze_frames import FrameStacks  # imports this module

            self._frames = FrameStacks(self.n_slots)
            self.obs_shape: tuple[int, ...] = self._frames.shape
            self.obs_dtype = np.dtype(np.uint8)
            self.background = self._frames.background  # what every observation equals but for `foreground`
        else:
            self._frames = None
            self.background = None
            self.obs_shape = (N_SENSORS,)
            self.obs_dtype = np.dtype(np.float32)
            self._buf = np.zeros((self.n_slots,) + self.obs_shape, dtype=self.obs_dtype)

    @property
    def active(self) -> np.ndarray:
        """Boolean mask of the slots with an episode in progress (a copy)."""
        return self._active.copy()

    @property
    def state(self) -> np.ndarray:
        """float64 (n_slots, 5): every robot's x, y, heading, speed, angular velocity (a copy)."""
        return self._state.copy()

    def _check_open(self) -> None:
        if self._closed:
            raise EnvError(f"MazeSlots of {self.env_id!r} is closed; make a new one")

    def _observe(self, idx: np.ndarray, first: bool) -> None:
        """Write the observation of slots `idx` after a reset (`first`) or a step."""
        state = self._state[idx]
        if self._frames is None:
            self._buf[idx] = sensors(state)
        else:
            self._frames.draw(idx, state[:, X], state[:, Y], first)

    def _observations(self, idx: np.ndarray | None = None) -> np.ndarray:
        """Fresh observations of slots `idx` (all when None): images (k, 84, 84, 4) uint8, or sensors (k, 11)."""
        if self._frames is not None:
            return self._frames.observations(idx)
        return self._buf.copy() if idx is None else self._buf[idx]

    def foreground(self, slots) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Image slots only: rectangles (i, top, left, bottom, right) outside which the observation of slots[i]
        equals `background` (the robot's disk of each frame; the maze, while zero frames remain after a reset)."""
        if self._frames is None:
            raise EnvError(f"{self.env_id!r} observes sensors, not images: it has no foreground")
        return self._frames.foreground(slots)

    def reset_slots(self, slots, seeds) -> np.ndarray:
        """Start a new episode in each of `slots`; other slots are untouched.

        Args:
            slots: distinct slot indices, any order.
            seeds: one integer in [0, 2**32) per slot, checked and ignored (the maze is deterministic).

        Returns:
            The first observation of each new episode, in the order of `slots`.
        """
        self._check_open()
        slots, _ = check_reset_args(slots, seeds, self.n_slots)
        slots = slots.astype(np.int64)
        self._state[slots] = start_state(slots.size)
        self._t[slots] = 0
        self._dist[slots] = goal_distance(self._state[slots])
        self._active[slots] = True
        self._observe(slots, first=True)
        return self._observations(slots)

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One step in every active slot.

        Args:
            actions: (n_slots, 2) real numbers, the raw network outputs; idle
                slots' rows are ignored, active ones must be finite.

        Returns:
            ``(obs, rewards, done, frames)``: obs (n_slots, ...), fresh (images:
            a C-contiguous NHWC view of a fresh array);
            rewards float64; done bool, True on the step that ends a slot's
            episode, after which the slot is idle; frames int64, 1 per active
            slot. Idle slots: 0, False, 0.
        """
        self._check_open()
        actions = check_maze_actions(actions, self.n_slots, self._active, self.env_id)
        rewards = np.zeros(self.n_slots, dtype=np.float64)
        done = np.zeros(self.n_slots, dtype=bool)
        frames = np.zeros(self.n_slots, dtype=np.int64)
        idx = np.flatnonzero(self._active)
        if idx.size:
            self._state[idx] = state = move(self._state[idx], actions[idx])
            self._t[idx] += 1
            dist = goal_distance(state)
            end = self._t[idx] >= self.episode_frames
            if self.reward_mode == "per-step":
                rewards[idx] = self._dist[idx] - dist  # -(d_t - d_{t-1})
            else:
                rewards[idx] = np.where(end, -dist, 0.0)
            self._dist[idx] = dist
            done[idx], frames[idx] = end, 1
            self._active[idx[end]] = False
            self._observe(idx, first=False)
        return self._observations(), rewards, done, frames

    def behaviors(self, slots) -> np.ndarray:
        """float64 (len(slots), 2): the (x, y) of each slot now; after its episode ended, its final position."""
        slots = np.asarray(slots).reshape(-1)
        if slots.size and (slots.dtype.kind not in "iu" or slots.min() < 0 or slots.max() >= self.n_slots):
            raise EnvError(f"slot indices must be integers in [0, {self.n_slots - 1}], got {slots.tolist()}")
        return self._state[slots.astype(np.int64)][:, [X, Y]]

    metadata = {"render_fps": 30}  # videos of an episode: one frame per step

    def render(self, slot: int, scale: int = 4) -> np.ndarray:
        """uint8 (210 * scale, 200 * scale, 3): the maze with slot `slot`'s robot, for videos."""
        from deepga_cli.envs.maze_render import render_rgb  # imports this module

        x, y, heading = self._state[int(slot), [X, Y, HEADING]]
        return render_rgb(x, y, heading, scale)

    def close(self) -> None:
        """Mark the slots closed (they hold no threads or files)."""
        self._closed = True

    def __enter__(self) -> MazeSlots:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _check_spec(spec: EnvSpec) -> None:
    if spec.game not in GAMES.values():
        raise EnvError(f"env {spec.id!r}: {spec.game!r} is not a Hard Maze game; choose one of {sorted(GAMES.values())}")
    if spec.profile not in PROFILES:
        raise UnknownNameError(
            f"profile {spec.profile!r} of {spec.id!r} is not a Hard Maze profile; choose one of {list(PROFILES)}")


def env_info(spec: EnvSpec) -> EnvInfo:
    """Observation shape and outputs of a Hard Maze `spec`: two continuous outputs, a 2-number behaviour."""
    from deepga_cli.envs.registry import EnvInfo

    _check_spec(spec)
    if spec.game == "image-hard-maze":
        return EnvInfo((OBS_SIZE, OBS_SIZE, 4), "uint8", 2, "continuous", bc_dim=MazeSlots.bc_dim)
    return EnvInfo((N_SENSORS,), "float32", 2, "continuous", bc_dim=MazeSlots.bc_dim)


def make_slots(spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1) -> MazeSlots:
    """The family hook `deepga_cli.envs.make_slots` calls for Hard Maze specs (`num_threads`: checked, unused)."""
    _check_spec(spec)
    _check_int("num_threads", num_threads, 1, 1024)
    return MazeSlots(spec.game, n_slots, max_frames, spec.profile, spec.id)


class HardMazeEnv(gymnasium.Env):
    """The Hard Maze with the original's sensors as a plain Gymnasium env (``deepga/HardMaze-v0``).

    Args:
        render_mode: None or "rgb_array" (`maze_render.render_rgb`, `render_scale` px per unit).
        reward_mode: "final-distance" (return = -final distance) or "per-step".
        max_frames: cap in steps (an episode lasts min(400, max_frames)).
        render_scale: pixels per maze unit of the rendering.

    The action is the two raw outputs (turn, drive), Box [-0.5, 0.5]^2;
    values outside are accepted (the dynamics clip them). `terminated` is
    True after step 400, `truncated` when `max_frames` ends it earlier. `info`
    holds the position "x", "y" and the "distance" to the goal.

    Example:
        >>> env = gymnasium.make("deepga/HardMaze-v0")
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}
    _game = "hard-maze"

    def __init__(self, render_mode: str | None = None, reward_mode: str = DEFAULT_PROFILE,
                 max_frames: int = DEFAULT_MAX_FRAMES, render_scale: int = 4):
        if render_mode not in (None, "rgb_array"):
            raise EnvError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.render_scale = _check_int("render_scale", render_scale, 1, 64)
        name = next(short for short, game in GAMES.items() if game == self._game)
        self._slots = MazeSlots(self._game, 1, max_frames, reward_mode, GYM_IDS[name])
        if self._slots.obs_dtype == np.uint8:
            self.observation_space = spaces.Box(0, 255, self._slots.obs_shape, np.uint8)
        else:
            self.observation_space = spaces.Box(0.0, 1.0, self._slots.obs_shape, np.float32)
        self.action_space = spaces.Box(-0.5, 0.5, (2,), np.float32)
        self._playing = False

    def _info(self) -> dict:
        x, y = self._slots.behaviors(np.array([0]))[0]
        return {"x": float(x), "y": float(y), "distance": float(np.hypot(x - GOAL[0], y - GOAL[1]))}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)  # the maze draws nothing: the seed only seeds self.np_random
        obs = self._slots.reset_slots(np.array([0]), np.array([0]))[0]
        self._playing = True
        return np.ascontiguousarray(obs), self._info()

    def step(self, action):
        if not self._playing:
            raise EnvError(f"{self._slots.env_id}: step before reset() or after the episode ended; call reset()")
        action = np.asarray(action)
        if action.shape != (2,):
            raise EnvError(f"{self._slots.env_id}: the action must have shape (2,) (turn, drive), got shape {action.shape}")
        obs, rewards, done, _ = self._slots.step(action[None])
        self._playing = not done[0]
        ended_by_length = bool(done[0]) and self._slots._t[0] >= EPISODE_STEPS
        truncated = bool(done[0]) and not ended_by_length
        return np.ascontiguousarray(obs[0]), float(rewards[0]), ended_by_length, truncated, self._info()

    def render(self):
        if self.render_mode is None:
            return None
        from deepga_cli.envs.maze_render import render_rgb  # imports this module

        x, y, heading = self._slots._state[0, [X, Y, HEADING]]
        return render_rgb(x, y, heading, self.render_scale)


class ImageHardMazeEnv(HardMazeEnv):
    """The Image Hard Maze: observations uint8 (84, 84, 4), the last 4 bird's-eye frames (``deepga/ImageHardMaze-v0``)."""

    _game = "image-hard-maze"


def _register() -> None:
    """Register both ids with Gymnasium, once (a second import or reload finds them there)."""
    for name, cls in (("HardMaze", "HardMazeEnv"), ("ImageHardMaze", "ImageHardMazeEnv")):
        if GYM_IDS[name] not in gymnasium.registry:
            gymnasium.register(id=GYM_IDS[name], entry_point=f"deepga_cli.envs.maze:{cls}")


_register()
