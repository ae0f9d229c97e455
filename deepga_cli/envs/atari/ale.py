"""ale-py, the ROMs and the Atari profile "deepga-v1": what every Atari slot kind reads (Such et al. 2018, Sec. 4.1).

`AtariProfile` says how emulator frames become agent steps and observations
(see deepga_cli/envs/atari/vector.py for the whole pipeline); `ale` imports
ale-py or names the package to install; `rom_path` finds a game's ROM with a
clear error for an unknown one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from deepga_cli.envs.base import EnvSpec, Slots
from deepga_cli.errors import DependencyMissingError, EnvError, UnknownNameError

ALE_SEED_MODULUS = 2**31  # ale-py's reset seeds are C++ ints; only values >= 0 reseed
MIN_ALE_PY = (0, 12)  # partial resets with per-slot seeds; the frame cap counted in frames, not steps


@dataclass(frozen=True)
class AtariProfile:
    """How emulator frames become agent steps and observations (deepga_cli/envs/atari/vector.py says what each does)."""

    frame_skip: int = 4  # emulator frames per agent step; the action repeats, rewards add up
    maxpool: bool = True  # observe the pixel max of a step's last two frames (sprites flicker)
    obs_size: int = 84  # grey frames resized to obs_size x obs_size (OpenCV INTER_AREA)
    stack_frames: int = 4  # frames per observation, oldest first, newest last
    noop_max: int = 30  # reset plays k NOOP frames, k uniform on 0 .. noop_max - 1, from the seed
    fire_reset: bool = False  # ale-py's one FIRE frame after the no-ops (the paper's code used 2 steps)
    sticky_actions: float = 0.0  # repeat_action_probability: the paper used none
    full_action_space: bool = False  # False: the game's minimal action set (Frostbite 18, Pong 6)
    episodic_life: bool = False  # False: losing a life does not end the episode, game over does
    reward_clipping: bool = False  # False: the fitness is the unclipped game score


PROFILES = {"deepga-v1": AtariProfile()}  # what the registry's Atari profile names mean (paper-2018: paper2018.py)


def profile_of(spec: EnvSpec) -> AtariProfile:
    """The profile `spec` names."""
    try:
        return PROFILES[spec.profile]
    except KeyError:
        raise UnknownNameError(
            f"profile {spec.profile!r} of {spec.id!r} is not an Atari profile; choose one of {list(PROFILES)}"
        ) from None


def load_ale():
    """The ale_py module (>= 0.12), or a DependencyMissingError naming the package."""
    try:
        import ale_py
        import ale_py.vector_env  # noqa: F401  (the C++ vector env)
    except ImportError as e:
        raise DependencyMissingError(
            f"Atari envs need ale-py >= 0.12 (import failed: {e}); install it with `pip install 'ale-py>=0.12,<0.13'`"
        ) from None
    version = tuple(int(part) for part in ale_py.__version__.split("+")[0].split(".")[:2])
    if version < MIN_ALE_PY:
        raise DependencyMissingError(
            f"Atari envs need ale-py >= 0.12 (its vector env's partial seeded resets), found {ale_py.__version__};"
            " upgrade with `pip install 'ale-py>=0.12,<0.13'`"
        )
    return ale_py


def rom_path(game: str, env_id: str) -> str:
    """Path of ROM `game` (of env `env_id`), checked by ale-py."""
    ale_py = load_ale()
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ale-py warns before returning None for an unknown ROM
        path = ale_py.roms.get_rom_path(game)
    if path is None:
        raise EnvError(f"env {env_id!r}: ale-py {ale_py.__version__} ships no ROM {game!r}; see `deepga envs`")
    return str(path)


def new_interface(rom: str, **settings):
    """An `ale_py.ALEInterface` with `settings` applied, then the ROM at `rom` loaded (ALE reads its settings
    when it loads a ROM), its log quiet but for errors: the one set-up every Atari family builds on.

    `settings`: ALE setting -> value, set by type (a bool by setBool, an int by setInt, a float by setFloat),
    e.g. ``repeat_action_probability=0.0, random_seed=0``."""
    ale_py = load_ale()
    ale_py.ALEInterface.setLoggerMode(ale_py.LoggerMode.Error)
    ale = ale_py.ALEInterface()
    for name, value in settings.items():
        if isinstance(value, bool):
            ale.setBool(name, value)
        elif isinstance(value, int):
            ale.setInt(name, value)
        else:
            ale.setFloat(name, float(value))
    ale.loadROM(rom)
    return ale


@cache
def action_names(game: str, full_action_space: bool) -> tuple[str, ...]:
    """Names of the game's action set (loads the ROM once, ~0.2 s)."""
    ale = new_interface(rom_path(game, game))
    actions = ale.getLegalActionSet() if full_action_space else ale.getMinimalActionSet()
    return tuple(a.name for a in actions)



class ProfileSlots(Slots):
    """What every "deepga-v1" slot kind shares: the observation layout its profile fixes."""

    profile: AtariProfile

    @property
    def obs_shape(self) -> tuple[int, int, int]:
        """Shape of one slot's observation: (84, 84, 4), channel 3 the newest frame."""
        return (self.profile.obs_size, self.profile.obs_size, self.profile.stack_frames)

    @property
    def obs_dtype(self):
        """numpy dtype of observations (uint8; the policy scales to [0, 1])."""
        return np.dtype(np.uint8)
