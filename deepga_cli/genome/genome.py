"""A genome: an init seed and the list of mutation seeds (paper Sec. 3.1, Eq. 1).

``theta^0 = phi(tau_0)``, ``theta^n = theta^{n-1} + sigma_n * eps(tau_n)``.
Here every seed ``tau`` is an offset into the shared noise table and every
mutation carries its own sigma (schedules anneal it), stored as float32: the
value the decoder multiplies with.  A genome is immutable and hashable; it is
what crosses process and machine boundaries, never the weights.

A derived genome (the SI's smaller seeds, `deepga_cli.genome.derived`) also
keeps each mutation's child index, from which its offsets follow; it equals
and hashes like the plain genome with the same offsets.
"""

from __future__ import annotations

import hashlib
import struct
from itertools import chain, repeat
from dataclasses import dataclass, field

import numpy as np

from deepga_cli.genome import derived

OFFSET_BITS = 28  # the paper's seeds: offsets below 2^28 index a 250M-float table


def f32(x: float) -> float:
    """`x` rounded to float32 (as a Python float): the sigma the decoder uses."""
    return float(np.float32(x))


def f32_tuple(values) -> tuple[float, ...]:
    """`values` rounded to float32, as Python floats; one float object per run of equal values.

    A long genome's sigmas are a few runs (one per schedule step), so this holds a few objects
    where ``tolist()`` would make one per mutation.
    """
    with np.errstate(over="ignore"):
        arr = np.asarray(values, dtype=np.float32).reshape(-1)
    bits = arr.view(np.uint32)  # runs of equal bits: -0.0 stays -0.0 (the decoder's sums can tell)
    starts = np.flatnonzero(np.r_[True, bits[1:] != bits[:-1]]) if arr.size else np.zeros(0, dtype=np.intp)
    if len(starts) * 8 > arr.size:
        return tuple(arr.tolist())
    return expand_runs(zip(np.diff(np.r_[starts, arr.size]).tolist(), arr[starts].tolist()))


@dataclass(frozen=True)
class Genome:
    """Init offset plus ``(offset, sigma)`` mutations, oldest first."""

    init: int
    offsets: tuple[int, ...] = ()
    sigmas: tuple[float, ...] = ()  # one per offset, stored rounded to float32
    # Derived genomes only: the child index of every mutation (offsets follow from them); None for a
    # plain genome. Not part of equality, hash or digest: a derived genome equals its plain form.
    children: tuple[int, ...] | None = field(default=None, compare=False, hash=False)

    def __post_init__(self):
        if len(self.offsets) != len(self.sigmas):
            raise ValueError("a genome needs one sigma per mutation offset")
        if self.children is not None:
            if len(self.children) != len(self.offsets):
                raise ValueError("a derived genome needs one child index per mutation offset")
            kids = tuple(self.children)
            if set(map(type, kids)) - {int} or (kids and not 0 <= min(kids) <= max(kids) < derived.NOT_DERIVED):
                kids = tuple(map(derived.check_index, kids))  # the slow path names the bad index
            object.__setattr__(self, "children", kids)
        # Store exactly what the decoder uses (ints, float32 sigmas), so that a genome
        # built with sigma 0.002 equals (and hashes like) the same genome read from a file.
        object.__setattr__(self, "init", int(self.init))
        offsets = tuple(self.offsets)
        if set(map(type, offsets)) - {int}:  # numpy integers, bools: stored as plain ints
            offsets = tuple(map(int, offsets))
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "sigmas", f32_tuple(self.sigmas))

    def __len__(self) -> int:
        """Number of mutations."""
        return len(self.offsets)

    def child(self, offset: int, sigma: float) -> Genome:
        """This genome plus one mutation at a given offset (the result is a plain genome)."""
        return Genome(self.init, self.offsets + (int(offset),), self.sigmas + (f32(sigma),))

    @classmethod
    def derived_root(cls, init: int) -> Genome:
        """An initialisation that starts a derived lineage (children = ())."""
        return cls(init, children=())

    def derived_child(self, index: int, sigma: float, modulus: int) -> Genome:
        """This derived genome plus the mutation of child `index`, its offset derived from the lineage.

        Args:
            index: the child's index among its parent's offspring, in [0, 2^32 - 1); unique per parent.
            sigma: the mutation power.
            modulus: ``derived.modulus(table length, n_params)``; offsets land in [0, modulus).

        Example:
            >>> g = Genome.derived_root(12345).derived_child(0, 0.002, 4_335_951)
            >>> g.offsets, g.children
            ((1927669,), (0,))
        """
        if self.children is None:
            raise ValueError("derived_child needs a derived genome; start the lineage with Genome.derived_root(init)")
        index = derived.check_index(index)
        identity = derived.step(self._lineage(modulus), index)
        kid = Genome(self.init, self.offsets + (derived.offset(identity, modulus),), self.sigmas + (f32(sigma),),
                     self.children + (index,))
        object.__setattr__(kid, "_lineage_cache", (modulus, identity))
        return kid

    def _lineage(self, modulus: int) -> bytes:
        """id_M of this derived genome, remembered so that a child costs one hash, not M."""
        cached = self.__dict__.get("_lineage_cache")
        if cached is None or cached[0] != modulus:
            cached = (modulus, derived.lineage(self.init, self.children, modulus))
            object.__setattr__(self, "_lineage_cache", cached)
        return cached[1]

    @property
    def parent(self) -> Genome | None:
        """The genome one mutation shorter (derived if this one is), or None for an initialisation."""
        if not self.offsets:
            return None
        children = None if self.children is None else self.children[:-1]
        return Genome(self.init, self.offsets[:-1], self.sigmas[:-1], children)

    @property
    def mutations(self) -> list[tuple[int, float]]:
        return list(zip(self.offsets, self.sigmas))

    def digest(self) -> str:
        """SHA-256 of the seeds alone (init, offsets, float32 sigma bits): the genome's identity."""
        h = hashlib.sha256()
        h.update(struct.pack("<QQ", self.init, len(self.offsets)))
        h.update(np.asarray(self.offsets, dtype="<u8").tobytes())
        h.update(np.asarray(self.sigmas, dtype="<f4").tobytes())
        return h.hexdigest()

    def max_offset(self) -> int:
        return max((self.init,) + self.offsets)


def sigma_runs(sigmas) -> list[tuple[int, float]]:
    """Run-length encoding ``[(count, sigma), ...]`` of a sigma sequence."""
    values = tuple(sigmas)
    if not values:
        return []
    arr = np.asarray(values, dtype=np.float64)
    starts = np.flatnonzero(np.r_[True, arr[1:] != arr[:-1]])  # == as Python compares: NaN alone, -0.0 with 0.0
    counts = np.diff(np.r_[starts, arr.size])
    return [(c, values[i]) for i, c in zip(starts.tolist(), counts.tolist())]


def expand_runs(runs) -> tuple[float, ...]:
    """Inverse of `sigma_runs`: the sigma sequence of ``[(count, sigma), ...]``."""
    return tuple(chain.from_iterable(repeat(s, c) for c, s in runs))
