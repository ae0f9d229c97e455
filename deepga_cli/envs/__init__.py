"""Environments: the registry of names and the vectorised episode slots the evaluator plays.

`resolve_env` turns a user's name into an `EnvSpec`; `env_info` says what a
policy for it must take and give; `make_slots` builds the slots an evaluator
steps. Atari (Such et al. 2018, Sec. 4.1) lives in `atari`; this layer knows
nothing of genomes, policies or the engine.
"""

from deepga_cli.envs.atari import AtariSlots, EpisodeRecord, play_episode
from deepga_cli.envs.registry import (
    ATARI_GAMES,
    FAMILIES,
    PAPER_ATARI_GAMES,
    EnvInfo,
    EnvSpec,
    env_info,
    env_names,
    make_slots,
    resolve_env,
)

__all__ = [
    "AtariSlots", "EpisodeRecord", "play_episode", "ATARI_GAMES", "FAMILIES", "PAPER_ATARI_GAMES", "EnvInfo", "EnvSpec",
    "env_info", "env_names", "make_slots", "resolve_env",
]
