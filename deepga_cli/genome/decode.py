"""Decode a genome into its flat float32 parameter vector: one pure function.

``theta = init(table[i0 : i0+N])``, then for each mutation in order
``theta = theta + float32(sigma * table[i : i+N])``, all in float32 with the
product rounded before the add (no fused multiply-add), so numpy, torch CPU
and CUDA give the same bytes (docs/design.md, invariant 1).

`decode` gives exactly the bytes of `decode_naive` (the formula as a plain
loop) but walks the vector in cache-sized blocks, applying every mutation to
a block while it sits in cache, so only the noise streams from memory.
`ParentCache` keeps decoded parents so an offspring costs one vector add.

Noise is read only through `NoiseTable.window(s)`, which verify every block
on first touch, and every result is checked to be finite before it is
returned (NonFiniteWeightsError: finite sigmas can still overflow float32).
"""

from __future__ import annotations

import math
import warnings
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from deepga_cli.errors import DgaSeedRangeError, NonFiniteWeightsError
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.cpus import available_cpus
from deepga_cli.genome.noise import NoiseTable

# Floats per block of `decode`: 256 KiB, so a block of theta and its product (512 KiB) stay in a
# core's L2 while every mutation is applied; at or near the best of 64 KiB-1 MiB on the 2-core
# dev VM (2 MiB L2 per core, ~1.4 us per numpy call), where 128 KiB was up to 15% slower.
BLOCK = 1 << 16
# Floats per block of `mutate`: 1 MiB. The product is written straight into `out` and the parent
# added in place, so the add works on lines already in cache; measured 1.1x a plain `np.add`
# against 1.5x for 128 KiB blocks through a scratch buffer (benchmarks/decode.py).
MUTATE_BLOCK = 1 << 18


def check_offsets(genome: Genome, n_params: int, table: NoiseTable) -> None:
    """Raise DgaSeedRangeError unless every window ``[offset, offset + N)`` lies in the table."""
    limit = len(table) - n_params
    if limit < 0:
        raise DgaSeedRangeError(
            f"the network has {n_params:,} parameters but the noise table only {len(table):,} values;"
            " use a longer table"
        )
    lo, hi = min((genome.init,) + genome.offsets), genome.max_offset()
    if hi > limit or lo < 0:
        bad = hi if hi > limit else lo
        raise DgaSeedRangeError(
            f"seed offset {bad:,} is out of range: offsets must be in [0, {limit:,}] for {n_params:,}"
            f" parameters in a table of {len(table):,}; the genome was made with another table"
        )


def check_finite(theta: np.ndarray, genome: Genome, arch: Architecture) -> np.ndarray:
    """`theta` itself, or NonFiniteWeightsError naming the first inf/NaN weight and the genome's largest sigma."""
    finite = np.isfinite(theta)
    if finite.all():
        return theta
    bad = np.flatnonzero(~finite)
    first = int(bad[0])
    tensor = next(t.name for t in arch.tensors() if t.offset <= first < t.offset + t.size)
    largest = max((abs(s) for s in genome.sigmas), default=0.0)
    raise NonFiniteWeightsError(
        f"decoding gives {bad.size:,} weight(s) that are inf or NaN (the first is {theta[first]} at index {first:,},"
        f" in {tensor}): the genome's sigmas (largest |sigma| {largest:g}) overflow float32; such a genome has no"
        " weights to play or export"
    )


def init_params(arch: Architecture, table: NoiseTable, offset: int) -> np.ndarray:
    """theta^0: the table window at `offset`, scaled per tensor; biases +0.0."""
    window = table.window(offset, arch.n_params)
    theta = np.zeros(arch.n_params, dtype=np.float32)
    for t in arch.tensors():
        if t.init == "zeros" or t.std == 0.0:
            continue
        src = window[t.offset : t.offset + t.size]
        dst = theta[t.offset : t.offset + t.size]
        if t.init == "scaled":
            # The scale is the float32 of std / sqrt(fan_in), as in the paper's code.
            np.multiply(src, np.float32(t.std / math.sqrt(t.fan_in)), out=dst)
        else:  # "normc": every output column scaled to norm `std` (Salimans et al. 2017)
            w = src.reshape(t.fan_in, -1)
            norms = np.sqrt(np.square(w, dtype=np.float64).sum(axis=0))
            scale = (t.std / np.maximum(norms, 1e-30)).astype(np.float32)
            np.multiply(w, scale, out=dst.reshape(t.fan_in, -1))
    return theta


def decode_naive(genome: Genome, arch: Architecture, table: NoiseTable) -> np.ndarray:
    """The decode formula as a plain loop over mutations: the reference."""
    check_offsets(genome, arch.n_params, table)
    theta = init_params(arch, table, genome.init)
    n = arch.n_params
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported by check_finite, once
        for offset, sigma in genome.mutations:
            theta = theta + np.float32(sigma) * table.window(offset, n)
    return check_finite(theta, genome, arch)


def _accumulate(theta: np.ndarray, muts: list[tuple[np.ndarray, np.float32]], lo: int, hi: int) -> None:
    """Apply all mutations (verified noise windows and sigmas) to ``theta[lo:hi]`` in place, block by block."""
    tmp = np.empty(BLOCK, dtype=np.float32)
    with np.errstate(over="ignore", invalid="ignore"):  # per thread; an overflow is reported by check_finite
        for b0 in range(lo, hi, BLOCK):
            b1 = min(b0 + BLOCK, hi)
            acc = theta[b0:b1]
            t = tmp[: b1 - b0]
            for eps, sigma in muts:
                np.multiply(eps[b0:b1], sigma, out=t)
                np.add(acc, t, out=acc)


def _threads(threads: int | None) -> int:
    return max(1, threads) if threads is not None else available_cpus()


def decode(genome: Genome, arch: Architecture, table: NoiseTable, threads: int | None = None) -> np.ndarray:
    """Decode `genome`: the same bytes as `decode_naive`, streaming each noise window once.

    Args:
        genome: init offset and mutations.
        arch: the architecture the genome was evolved for (gives N and the init).
        table: the noise table the genome names.
        threads: threads to use (default: the CPUs this process may run on).

    Returns:
        A new float32 array of ``arch.n_params`` values.
    """
    check_offsets(genome, arch.n_params, table)
    n, k = arch.n_params, _threads(threads)
    windows = table.windows((genome.init,) + genome.offsets, n, threads=k)  # verifies what the decode reads
    theta = init_params(arch, table, genome.init)
    if not len(genome):
        return check_finite(theta, genome, arch)
    muts = [(eps, np.float32(s)) for eps, s in zip(windows[1:], genome.sigmas)]
    # Split into k contiguous spans of whole blocks; each thread owns one.
    per = -(-n // (k * BLOCK)) * BLOCK
    spans = [(lo, min(lo + per, n)) for lo in range(0, n, per)]
    if len(spans) == 1:
        _accumulate(theta, muts, 0, n)
    else:
        with ThreadPoolExecutor(len(spans)) as pool:
            list(pool.map(lambda s: _accumulate(theta, muts, *s), spans))
    return check_finite(theta, genome, arch)


def mutate(parent: np.ndarray, offset: int, sigma: float, table: NoiseTable, out: np.ndarray | None = None) -> np.ndarray:
    """``parent + float32(sigma * table[offset:offset+N])`` in one pass, into `out` if given."""
    n = parent.shape[0]
    out = np.empty_like(parent) if out is None else out
    eps = table.window(offset, n)
    with np.errstate(over="ignore", invalid="ignore"):  # ParentCache reports an overflow, once
        return _mutate_into(out, parent, eps, np.float32(sigma))


def _mutate_into(out: np.ndarray, parent: np.ndarray, eps: np.ndarray, s: np.float32) -> np.ndarray:
    n = parent.shape[0]
    if np.may_share_memory(out, parent):  # in place: the product needs a scratch buffer
        tmp = np.empty(min(n, MUTATE_BLOCK), dtype=np.float32)
        for b0 in range(0, n, MUTATE_BLOCK):
            b1 = min(b0 + MUTATE_BLOCK, n)
            t = tmp[: b1 - b0]
            np.multiply(eps[b0:b1], s, out=t)
            np.add(parent[b0:b1], t, out=out[b0:b1])
        return out
    for b0 in range(0, n, MUTATE_BLOCK):
        b1 = min(b0 + MUTATE_BLOCK, n)
        o = out[b0:b1]
        np.multiply(eps[b0:b1], s, out=o)  # the product, rounded to float32 ...
        np.add(o, parent[b0:b1], out=o)  # ... then the add (same bytes as parent + product)
    return out


def decode_torch(genome: Genome, arch: Architecture, table: NoiseTable, noise=None, device: str = "cpu"):
    """Decode with torch ops on `device` (`noise`: the table as a tensor already there).

    ``theta + s * eps`` as two separate ops (never ``torch.add(..., alpha=s)``,
    which fuses on CPU), so the bytes equal `decode_naive`'s.
    """
    import torch

    check_offsets(genome, arch.n_params, table)
    if noise is None:
        with warnings.catch_warnings():  # the table is read-only; torch only reads it
            warnings.simplefilter("ignore", UserWarning)
            noise = torch.from_numpy(table.data).to(device)
    theta = torch.from_numpy(init_params(arch, table, genome.init)).to(device)
    n = arch.n_params
    for offset, sigma in genome.mutations:
        s = torch.tensor(sigma, dtype=torch.float32, device=device)
        theta = theta + s * noise[offset : offset + n]
    if not bool(torch.isfinite(theta).all()):
        check_finite(theta.cpu().numpy(), genome, arch)
    return theta


class ParentCache:
    """Decoded genomes kept by identity, so an offspring of a cached parent costs one add.

    The evaluator keeps the current generation's parents here; `get` decodes a
    genome from its cached parent (one `mutate`), from itself if cached, or in
    full otherwise. Least recently used entries leave first.
    """

    def __init__(self, arch: Architecture, table: NoiseTable, capacity: int = 32, threads: int | None = 1):
        self.arch, self.table, self.capacity, self.threads = arch, table, capacity, threads
        self._store: OrderedDict[Genome, np.ndarray] = OrderedDict()
        self.full_decodes = 0  # for tests and benchmarks: how often the cache missed

    def __contains__(self, genome: Genome) -> bool:
        return genome in self._store

    def _put(self, genome: Genome, theta: np.ndarray) -> None:
        self._store[genome] = theta
        self._store.move_to_end(genome)
        while len(self._store) > self.capacity:
            self._store.popitem(last=False)

    def get(self, genome: Genome, keep: bool = False, out: np.ndarray | None = None) -> np.ndarray:
        """The weights of `genome`, written into `out` if given; `keep` caches them too.

        Without `out` a cached entry itself is returned: treat it as read-only.
        """
        cached = self._store.get(genome)
        if cached is not None:
            self._store.move_to_end(genome)
            if out is None:
                return cached
            np.copyto(out, cached)
            return out
        parent = genome.parent
        if parent is not None and parent in self._store:
            check_offsets(genome, self.arch.n_params, self.table)
            theta = mutate(self._store[parent], genome.offsets[-1], genome.sigmas[-1], self.table, out=out)
            check_finite(theta, genome, self.arch)
        else:
            self.full_decodes += 1
            theta = decode(genome, self.arch, self.table, threads=self.threads)
            if out is not None:
                np.copyto(out, theta)
                theta = out
        if keep:
            self._put(genome, theta if out is None else theta.copy())
        return theta

    def keep_only(self, genomes) -> None:
        """Decode and keep exactly `genomes` (a new generation's parents), dropping the rest."""
        wanted = list(dict.fromkeys(genomes))
        fresh = OrderedDict()
        for g in wanted:
            fresh[g] = self.get(g)
        self._store = fresh
        self.capacity = max(self.capacity, len(fresh))
