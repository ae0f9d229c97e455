"""Decode speed against the memory wall, on the paper's table and 4M-parameter Atari net.

A 1,000-mutation genome of `atari-large` (4,052,658 parameters) must stream
1000 * N * 4 bytes (16.2 GB) of noise from memory whatever the code does, so
the bound is that volume over the machine's read bandwidth, measured here in
the same run with numpy in as many threads as `decode` uses. Compared:

- `decode_naive` (the formula as a loop: one full pass over theta per mutation)
- `decode` (blocked: every mutation applied to a cache-resident block)
- `mutate` (an offspring from a cached parent) against one plain
  ``np.add(a, b, out=c)`` of the same size: the least an offspring can cost.

    python benchmarks/decode.py [--mutations 1000] [--repeats 4] [--wait 300]

Needs the paper's table in the cache (``deepga noise build``). Other jobs on
the machine distort the figures: the load average is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

try:
    import deepga_cli  # noqa: F401
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from deepga_cli.genome.decode import _threads, decode, decode_naive, mutate  # noqa: E402
from deepga_cli.genome.genome import Genome  # noqa: E402
from deepga_cli.genome.noise import NoiseSpec, NoiseTable  # noqa: E402
from deepga_cli.policies.registry import atari_large  # noqa: E402


def best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def read_bandwidth(data: np.ndarray, threads: int, reduce=np.maximum.reduce, total_bytes: float = 8e9) -> float:
    """Bytes/s of numpy reducing big slices of `data` (from memory, not cache) in `threads` threads."""
    chunk = 16 << 20 >> 2  # 16 MB slices, spread over the whole table so that the 300 MB L3 cannot hold them
    starts = list(range(0, len(data) - chunk, chunk))
    per_thread = int(total_bytes / threads / (chunk * 4)) + 1

    def work(k):
        for i in range(per_thread):
            lo = starts[(k * 31 + i * threads * 7) % len(starts)]
            reduce(data[lo : lo + chunk])

    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(work, range(threads)))  # warm up: page tables, threads
        t0 = time.perf_counter()
        list(pool.map(work, range(threads)))
        seconds = time.perf_counter() - t0
    return per_thread * threads * chunk * 4 / seconds


def arithmetic_rate(block: int = 1 << 16) -> float:
    """Elements/s of one float32 multiply plus one add on cache-resident blocks, one thread."""
    e, t, a = np.ones(block, np.float32), np.empty(block, np.float32), np.zeros(block, np.float32)
    s = np.float32(0.002)

    def run():
        for _ in range(200):
            np.multiply(e, s, out=t)
            np.add(a, t, out=a)

    return 200 * block / best(run, 5)


def wait_until_idle(max_wait_s: float, idle: float = 0.93) -> str:
    """Wait (up to `max_wait_s`) for 2 x 3 s of >= `idle` CPU idle; returns what was seen."""
    def snap():
        v = list(map(int, open("/proc/stat").readline().split()[1:]))
        return v[3] + v[4], sum(v)

    end, streak, seen = time.time() + max_wait_s, 0, 0.0
    while time.time() < end:
        a = snap()
        time.sleep(3)
        b = snap()
        seen = (b[0] - a[0]) / max(1, b[1] - a[1])
        streak = streak + 1 if seen >= idle else 0
        if streak >= 2:
            return f"quiet (CPU {seen:.0%} idle)"
    return f"NOT quiet (CPU {seen:.0%} idle after waiting {max_wait_s:.0f} s): figures are distorted"


def random_genome(rng: np.random.Generator, hi: int, mutations: int) -> Genome:
    """A genome of `mutations` paper-sigma mutations at offsets drawn from [0, hi] (the benchmarks' test case)."""
    return Genome(int(rng.integers(0, hi + 1)), tuple(int(x) for x in rng.integers(0, hi + 1, mutations)),
                  (0.002,) * mutations)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutations", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=4, help="rounds; each figure is the best over them")
    ap.add_argument("--skip-naive", action="store_true")
    ap.add_argument("--wait", type=float, default=0, help="first wait up to this many seconds for an idle CPU")
    args = ap.parse_args(argv)

    if args.wait and os.path.exists("/proc/stat"):
        print(wait_until_idle(args.wait))
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    t0 = time.perf_counter()
    table = NoiseTable.open(NoiseSpec(), build_missing=False)
    print(f"paper table: {len(table):,} floats, mapped in {time.perf_counter() - t0:.2f} s")
    arch = atari_large(n_outputs=18)
    n = arch.n_params
    rng = np.random.default_rng(0)
    hi = len(table) - n
    genome = random_genome(rng, hi, args.mutations)
    threads = _threads(None)

    volume = args.mutations * n * 4
    rate = arithmetic_rate()
    out = np.empty(n, dtype=np.float32)
    offsets = [int(x) for x in rng.integers(0, hi + 1, 64)]
    theta = decode(genome, arch, table)  # warm up; also the parent of the offspring below
    ref = None if args.skip_naive else decode_naive(genome, arch, table)
    # Interleave everything over the rounds and keep each figure's best, so that a burst of
    # another job's load distorts one round, not one figure.
    bw_sum = bw = 0.0
    t_fast = t_naive = t_mut = t_add = float("inf")
    k = 0
    for r in range(args.repeats):
        bw_sum = max(bw_sum, read_bandwidth(table.data, threads, np.add.reduce))
        bw = max(bw, bw_sum, read_bandwidth(table.data, threads, np.maximum.reduce))
        rate = max(rate, arithmetic_rate())
        t_fast = min(t_fast, best(lambda: decode(genome, arch, table), 1))
        if ref is not None and r < max(1, args.repeats - 1):
            t_naive = min(t_naive, best(lambda: decode_naive(genome, arch, table), 1))
        for _ in range(10):  # alternate, so that both see the same conditions
            o1, o2 = offsets[k % 64], offsets[(k + 1) % 64]
            k += 2
            t_mut = min(t_mut, best(lambda: mutate(theta, o1, 0.002, table, out=out), 1))
            t_add = min(t_add, best(lambda: np.add(theta, table.window(o2, n), out=out), 1))
    wall = volume / bw
    arith = args.mutations * n / rate / threads
    print(f"\nmemory: numpy read bandwidth with {threads} threads: {bw_sum / 1e9:.1f} GB/s summing, {bw / 1e9:.1f} GB/s"
          f" at best (max-reduce); {args.mutations} mutations x {n:,} floats = {volume / 1e9:.1f} GB of noise"
          f" -> memory bound {wall:.3f} s")
    print(f"arithmetic: one multiply + one add per element runs at {rate / 1e9:.2f} G elements/s per thread in cache"
          f" -> {args.mutations} x {n:,} on {threads} threads takes {arith:.3f} s even with no memory traffic")
    print(f"\ndecode        {t_fast:7.3f} s   {t_fast / wall:5.2f}x the memory bound,"
          f" {t_fast / max(wall, arith):.2f}x the larger bound   (target <= 0.7 s)")
    if ref is not None:
        same = np.array_equal(ref.view(np.uint32), theta.view(np.uint32))
        print(f"decode_naive  {t_naive:7.3f} s   {t_naive / wall:5.2f}x the memory bound   decode is {t_naive / t_fast:.1f}x"
              f" faster; bytes identical: {same}")
        if not same:
            print("ERROR: decode and decode_naive differ", file=sys.stderr)
            return 1
    print(f"\nmutate        {t_mut * 1e3:7.2f} ms  one offspring from a cached parent ({n:,} floats)")
    print(f"np.add        {t_add * 1e3:7.2f} ms  a plain add of the same size   mutate/add = {t_mut / t_add:.2f}"
          f"   (target <= 1.2)")
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
