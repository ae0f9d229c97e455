"""Named random streams: everything random in a run derives from its seed (docs/design.md, invariant 2).

A stream is keyed by (run seed, purpose, generation, index...) through
`numpy.random.SeedSequence`'s spawn key, never by a worker's position or a
global generator, so a run is the same with 1 worker or 64.
"""

from __future__ import annotations

import zlib

import numpy as np

PURPOSES = ("init", "parents", "mutation", "train-episode", "elite-episode", "archive", "eval-episode", "obs-stats")


def _purpose_key(purpose: str) -> int:
    if purpose not in PURPOSES:
        raise ValueError(f"unknown random stream purpose {purpose!r}")
    return zlib.crc32(purpose.encode())


def seed_sequence(run_seed: int, purpose: str, *keys: int) -> np.random.SeedSequence:
    """The SeedSequence of stream (purpose, *keys) of a run."""
    return np.random.SeedSequence(entropy=int(run_seed), spawn_key=(_purpose_key(purpose), *map(int, keys)))


def stream(run_seed: int, purpose: str, *keys: int) -> np.random.Generator:
    """A fresh Generator for stream (purpose, *keys) of a run."""
    return np.random.Generator(np.random.PCG64(seed_sequence(run_seed, purpose, *keys)))


def episode_seeds(run_seed: int, purpose: str, generation: int, index: int, n: int) -> list[int]:
    """Reset seeds (uint32) of `n` episodes of individual `index` in `generation`."""
    return [int(x) for x in seed_sequence(run_seed, purpose, generation, index).generate_state(n, np.uint32)]
