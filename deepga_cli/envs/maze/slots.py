"""`MazeSlots`: many Hard Maze episodes stepped together (see deepga_cli/envs/maze/__init__.py for the task).

Sensor observations come from `dynamics.sensors`, image frames from
`frames.FrameStacks`; a slot's state is float64 (x, y, heading, speed,
angular velocity) and nothing draws at random.
"""

from __future__ import annotations

import numpy as np

from deepga_cli.envs.base import Slots, check_int, check_reset_args
from deepga_cli.envs.maze.dynamics import HEADING, N_SENSORS, X, Y, goal_distance, move, sensors, start_state
from deepga_cli.envs.maze.frames import FrameStacks
from deepga_cli.envs.maze.render import render_rgb
from deepga_cli.envs.registry import FAMILIES
from deepga_cli.errors import EnvError, UnknownNameError

GAMES = FAMILIES["maze"].names()  # short name -> game key: {"HardMaze": "hard-maze", "ImageHardMaze": ...}
PROFILES = FAMILIES["maze"].profiles  # reward modes: "final-distance" (the default), "per-step"
DEFAULT_PROFILE = FAMILIES["maze"].default_profile
EPISODE_STEPS = DEFAULT_MAX_FRAMES = FAMILIES["maze"].max_frames  # 400: an episode, steps of one frame each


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


class MazeSlots(Slots):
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
    metadata = {"render_fps": 30}  # videos of an episode: one frame per step
    renders = True

    def __init__(self, game: str, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES,
                 reward_mode: str = DEFAULT_PROFILE, env_id: str | None = None):
        if game not in GAMES.values():
            raise EnvError(f"MazeSlots plays {sorted(GAMES.values())}, not {game!r}")
        if reward_mode not in PROFILES:
            raise UnknownNameError(
                f"reward mode {reward_mode!r} of the Hard Maze is not known; choose one of {list(PROFILES)}")
        self.game, self.reward_mode = game, reward_mode
        self.env_id = env_id or game
        self.n_slots = check_int("n_slots", n_slots, 1, 1 << 20)
        self.max_frames = check_int("max_frames", max_frames, 1, 2**31 - 1)
        self.episode_frames = min(EPISODE_STEPS, self.max_frames)
        self._state = start_state(self.n_slots)
        self._t = np.zeros(self.n_slots, dtype=np.int64)  # steps played in the current episode
        self._dist = goal_distance(self._state)  # distance to the goal after the latest step
        self._active = np.zeros(self.n_slots, dtype=bool)
        if game == "image-hard-maze":
            self._frames = FrameStacks(self.n_slots)
            self._shape, self._dtype = self._frames.shape, np.dtype(np.uint8)
            self.background = self._frames.background  # what every observation equals but for `foreground`
        else:
            self._frames = None
            self._shape, self._dtype = (N_SENSORS,), np.dtype(np.float32)
            self._buf = np.zeros((self.n_slots,) + self._shape, dtype=self._dtype)

    @property
    def obs_shape(self) -> tuple[int, ...]:
        """(11,) sensors, or (84, 84, 4) image frames, channel 3 the newest."""
        return self._shape

    @property
    def obs_dtype(self) -> np.dtype:
        """float32 sensors, or uint8 frames."""
        return self._dtype

    @property
    def steps(self) -> np.ndarray:
        """int64 (n_slots,): steps played in each slot's current (or latest) episode (a copy)."""
        return self._t.copy()

    @property
    def state(self) -> np.ndarray:
        """float64 (n_slots, 5): every robot's x, y, heading, speed, angular velocity (a copy)."""
        return self._state.copy()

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

    def render(self, slot: int, scale: int = 4) -> np.ndarray:
        """uint8 (210 * scale, 200 * scale, 3): the maze with slot `slot`'s robot, for videos."""
        x, y, heading = self._state[int(slot), [X, Y, HEADING]]
        return render_rgb(x, y, heading, scale)
