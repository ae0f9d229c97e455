"""What crosses a process (or Ray) boundary: the wire format both parallel evaluators share.

Only seeds travel (docs/design.md, invariant 3). Per generation the parents go
once to each worker as seed lists; then every episode travels as one item
``(key, genome code, reset seed, several)`` (`several`: one of several episodes
of its genome, `Episode.several`), where the genome code is

- ``("=", i)``: parent i itself (the elite, re-evaluated candidates);
- ``("+", i, offset, sigma)``: one mutation of parent i (an offspring);
- ``("g", init, offsets, sigmas)``: a genome spelt out in full;
- ``("w",)``: the fixed weights the worker was set up with (`deepga eval net.h5`).

A result comes back as ``(key, return, frames, behaviour)``: the episode's
key, its return (float), its game frames (int) and its behaviour
characteristic (a tuple of floats, or None where the env defines none).
"""

from __future__ import annotations

import numpy as np

from deepga_cli.genome.genome import Genome

FIXED_WEIGHTS = ("w",)


def encode(genome, parent_index: dict) -> tuple:
    """The wire form of a genome (or of the worker's fixed weights): a parent reference plus one mutation where possible."""
    if isinstance(genome, np.ndarray):
        return FIXED_WEIGHTS
    i = parent_index.get(genome)
    if i is not None:
        return ("=", i)
    p = genome.parent
    if p is not None:
        i = parent_index.get(p)
        if i is not None:
            return ("+", i, genome.offsets[-1], genome.sigmas[-1])
    return ("g", genome.init, genome.offsets, genome.sigmas)


def decode_wire(msg: tuple, parents: list[Genome], weights: np.ndarray | None = None):
    """Inverse of `encode` given the same parents (and, for ``("w",)``, the worker's fixed weights)."""
    if msg[0] == "=":
        return parents[msg[1]]
    if msg[0] == "+":
        return parents[msg[1]].child(msg[2], msg[3])
    if msg[0] == "w":
        if weights is None:
            raise ValueError("an episode of fixed weights reached a worker set up without weights")
        return weights
    return Genome(msg[1], tuple(msg[2]), tuple(msg[3]))


def encode_items(episodes, parents: list[Genome]) -> tuple[list, list]:
    """(wire parents, wire items) of `episodes` (objects with key, genome, seed, several)."""
    index = {g: i for i, g in enumerate(parents)}
    return [encode(g, {}) for g in parents], [(e.key, encode(e.genome, index), e.seed, e.several) for e in episodes]
