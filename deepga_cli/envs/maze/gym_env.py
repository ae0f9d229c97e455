"""The Hard Maze as plain Gymnasium envs: ``deepga/HardMaze-v0`` and ``deepga/ImageHardMaze-v0``.

Each wraps a one-slot `MazeSlots`, so Gymnasium's env and deepga's slots are
one implementation. `register` registers every maze id of deepga's registry
entry (the ids deepga records), entry point ``<this module>:<short name>Env``;
`deepga_cli.envs.maze` calls it on import, so ``gymnasium.make(
"deepga_cli.envs.maze:deepga/HardMaze-v0")`` works in a fresh process.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from deepga_cli.envs.base import check_int
from deepga_cli.envs.maze.dynamics import HEADING, X, Y
from deepga_cli.envs.maze.geometry import GOAL
from deepga_cli.envs.maze.render import render_rgb
from deepga_cli.envs.maze.slots import DEFAULT_MAX_FRAMES, DEFAULT_PROFILE, EPISODE_STEPS, GAMES, MazeSlots
from deepga_cli.envs.registry import FAMILIES
from deepga_cli.errors import EnvError


class HardMazeEnv(gymnasium.Env):
    """The Hard Maze with the original's sensors as a plain Gymnasium env (``deepga/HardMaze-v0``).

    Args:
        render_mode: None or "rgb_array" (`render.render_rgb`, `render_scale` px per unit).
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
        self.render_scale = check_int("render_scale", render_scale, 1, 64)
        name = next(short for short, game in GAMES.items() if game == self._game)
        self._slots = MazeSlots(self._game, 1, max_frames, reward_mode, FAMILIES["maze"].env_id(name))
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
        ended_by_length = bool(done[0]) and self._slots.steps[0] >= EPISODE_STEPS
        truncated = bool(done[0]) and not ended_by_length
        return np.ascontiguousarray(obs[0]), float(rewards[0]), ended_by_length, truncated, self._info()

    def render(self):
        if self.render_mode is None:
            return None
        x, y, heading = self._slots.state[0, [X, Y, HEADING]]
        return render_rgb(x, y, heading, self.render_scale)


class ImageHardMazeEnv(HardMazeEnv):
    """The Image Hard Maze: observations uint8 (84, 84, 4), the last 4 bird's-eye frames (``deepga/ImageHardMaze-v0``)."""

    _game = "image-hard-maze"


def register() -> None:
    """Register every maze id of deepga's registry with Gymnasium, once (a second import or reload finds them)."""
    family = FAMILIES["maze"]
    for short in family.names():
        env_id = family.env_id(short)
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=f"{__name__}:{short}Env")
