"""A user's own Gymnasium envs, as a researcher would write them: importing this module registers them.

deepga names them ``user_envs:PickSide-v0`` (Gymnasium's ``module:Id``
convention); the tests put this folder on the path, as a user's project would be.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

STEPS = 16  # every episode lasts this many steps


class PickSide(gymnasium.Env):
    """Each step shows two numbers; the action (Discrete(2)) that names the larger one earns 1. Seeded, 16 steps."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None):
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = spaces.Discrete(2)
        self._obs = np.zeros(2, np.float32)
        self._t = 0

    def _draw(self) -> np.ndarray:
        self._obs = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        return self._obs.copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._t = 0
        return self._draw(), {}

    def step(self, action):
        reward = float(int(action) == int(np.argmax(self._obs)))
        self._t += 1
        return self._draw(), reward, self._t >= STEPS, False, {}

    def render(self):
        image = np.zeros((8, 16, 3), np.uint8)
        image[:, : 8 if self._obs[0] > self._obs[1] else 16] = 255
        return image


class PickSideImage(PickSide):
    """The same task seen as a 24x24x3 uint8 image: a bright column left or right of the middle."""

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode)
        self.observation_space = spaces.Box(0, 255, (24, 24, 3), np.uint8)

    def _draw(self) -> np.ndarray:
        super()._draw()
        image = np.zeros((24, 24, 3), np.uint8)
        image[:, 4 if self._obs[0] > self._obs[1] else 19] = 255
        return image


class DictObservations(PickSide):
    """A Dict observation space: deepga refuses it in one line."""

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode)
        self.observation_space = spaces.Dict({"a": spaces.Box(-1.0, 1.0, (2,), np.float32)})


class MultiDiscreteActions(PickSide):
    """A MultiDiscrete action space: deepga refuses it in one line."""

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode)
        self.action_space = spaces.MultiDiscrete([2, 2])


for _name, _cls in (("PickSide-v0", PickSide), ("PickSideImage-v0", PickSideImage),
                    ("DictObservations-v0", DictObservations), ("MultiDiscreteActions-v0", MultiDiscreteActions)):
    if _name not in gymnasium.registry:
        gymnasium.register(id=_name, entry_point=_cls, max_episode_steps=STEPS)
