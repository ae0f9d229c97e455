"""A genome: an init seed and the list of mutation seeds (paper Sec. 3.1, Eq. 1).

``theta^0 = phi(tau_0)``, ``theta^n = theta^{n-1} + sigma_n * eps(tau_n)``.
Here every seed ``tau`` is an offset into the shared noise table and every
mutation carries its own sigma (schedules anneal it), stored as float32: the
value the decoder multiplies with.  A genome is immutable and hashable; it is
what crosses process and machine boundaries, never the weights.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass

import numpy as np

OFFSET_BITS = 28  # the paper's seeds: offsets below 2^28 index a 250M-float table


def f32(x: float) -> float:
    """`x` rounded to float32 (as a Python float): the sigma the decoder uses."""
    return float(np.float32(x))


@dataclass(frozen=True)
class Genome:
    """Init offset plus ``(offset, sigma)`` mutations, oldest first."""

    init: int
    offsets: tuple[int, ...] = ()
    sigmas: tuple[float, ...] = ()  # one per offset, stored rounded to float32

    def __post_init__(self):
        if len(self.offsets) != len(self.sigmas):
            raise ValueError("a genome needs one sigma per mutation offset")
        # Store exactly what the decoder uses (ints, float32 sigmas), so that a genome
        # built with sigma 0.002 equals (and hashes like) the same genome read from a file.
        object.__setattr__(self, "init", int(self.init))
        object.__setattr__(self, "offsets", tuple(map(int, self.offsets)))
        with np.errstate(over="ignore"):
            object.__setattr__(self, "sigmas", tuple(np.asarray(self.sigmas, dtype=np.float32).tolist()))

    def __len__(self) -> int:
        """Number of mutations."""
        return len(self.offsets)

    def child(self, offset: int, sigma: float) -> Genome:
        """This genome plus one mutation."""
        return Genome(self.init, self.offsets + (int(offset),), self.sigmas + (f32(sigma),))

    @property
    def parent(self) -> Genome | None:
        """The genome one mutation shorter, or None for an initialisation."""
        if not self.offsets:
            return None
        return Genome(self.init, self.offsets[:-1], self.sigmas[:-1])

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
    runs: list[list] = []
    for s in sigmas:
        if runs and runs[-1][1] == s:
            runs[-1][0] += 1
        else:
            runs.append([1, s])
    return [(c, s) for c, s in runs]
