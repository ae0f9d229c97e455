"""Environments: the registry of names and the vectorised episode slots the evaluator plays.

`resolve_env` turns a user's name into an `EnvSpec`; `env_info` says what a
policy for it must take and give; `make_slots` builds the `Slots` an
evaluator steps. The layout:

- `base`: the spec and info types, the `Slots` interface, the argument checks;
- `registry`: the families and their facts (names, profiles, caps, default networks);
- `atari/`: ale-py's games (Such et al. 2018, Sec. 4.1), three slot kinds;
- `maze/`: the Hard Maze and the Image Hard Maze (Sec. 4.3), registered with Gymnasium;
- `gym`: MuJoCo (SI "Humanoid") and any other Gymnasium env, ``module:Id`` included.

This layer knows nothing of genomes, policies or the engine.
"""

from deepga_cli.envs.atari import AtariSlots, EpisodeRecord, play_episode
from deepga_cli.envs.base import EnvInfo, EnvSpec, Slots
from deepga_cli.envs.registry import (
    ATARI_GAMES,
    FAMILIES,
    PAPER_ATARI_GAMES,
    Family,
    default_network,
    env_aliases,
    env_info,
    env_names,
    eval_max_frames,
    make_slots,
    resolve_env,
)

__all__ = [
    "AtariSlots", "EpisodeRecord", "play_episode", "ATARI_GAMES", "FAMILIES", "PAPER_ATARI_GAMES", "EnvInfo", "EnvSpec",
    "Family", "Slots", "default_network", "env_aliases", "env_info", "env_names", "eval_max_frames", "make_slots", "resolve_env",
]
