"""Time to open `.dga` files that are long for their size: derived genomes and one-chain populations.

Issue 20 measured 10 us per mutation to open a derived genome (800k mutations
in a 100 KB file: 7.3 s) and 2 minutes and 6.8 GB for a 256 KB population
whose members form one chain (every member expanded into its own offset
list). This prints, side by side on the same files:

- a derived genome of `--mutations` Rice-coded child indices: `dga.loads`
  now, and the former reader's two loops (one `searchsorted` per Rice code,
  one hashing step per mutation, in Python) on the same bytes;
- a population of one chain of `--nodes` nodes, each a member: `dga.loads`
  (members built on demand) and then building one member, against expanding
  every member as the former reader did (on a shorter chain, since that is
  quadratic; the ratio is per node).

    python benchmarks/dga_read.py [--mutations 1000000] [--nodes 20000]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

try:
    import deepga_cli  # noqa: F401
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
REPO = Path(__file__).resolve().parents[1]

import numpy as np

from deepga_cli.genome import derived, dga
from deepga_cli.genome.encoding import rice_best_k, rice_encode
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseIdentity
from deepga_cli.policies.registry import mlp

NOISE = NoiseIdentity("numpy.random.RandomState.randn:float32", 123, 250_000_000, "0" * 64)
ARCH = mlp((8,), 4, hidden=(16,))
ENV = {"id": "LunarLander-v3", "profile": "deepga-v1"}


def best_of(fn, repeat: int = 3) -> float:
    """Best wall time of `repeat` calls; CPU time of that call too (a shared VM's queueing inflates the wall)."""
    best = (float("inf"), 0.0)
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        best = min(best, (time.perf_counter() - t, time.process_time() - c))
    CPU[fn] = best[1]
    return best[0]


CPU: dict = {}


def former_rice_decode(data: bytes, k: int, count: int) -> list[int]:
    """The reader before issue 20: a numpy searchsorted per code."""
    bits = np.unpackbits(np.frombuffer(data, dtype=np.uint8), bitorder="little")
    zeros = np.flatnonzero(bits == 0)
    weights = np.uint64(1) << np.arange(k, dtype=np.uint64)
    out, pos = [], 0
    for _ in range(count):
        end = int(zeros[np.searchsorted(zeros, pos)])
        out.append(((end - pos) << k) | int(bits[end + 1 : end + 1 + k] @ weights))
        pos = end + 1 + k
    return out


def former_offsets(init: int, children, modulus: int) -> tuple[int, ...]:
    """The reader before issue 20: a Python hashing step per mutation, struct-packed."""
    identity, out = derived.root(init, modulus), []
    for j in children:
        identity = hashlib.sha256(identity + struct.pack("<I", j)).digest()
        out.append(int.from_bytes(identity[:8], "little") % modulus)
    return tuple(out)


def derived_case(m: int) -> None:
    rng = np.random.default_rng(0)
    kids = rng.integers(0, 40, m)
    kids[rng.random(m) < 0.05] = 2_000  # long-lived parents' children: unary parts in the Rice code
    kids = [int(j) for j in kids]
    modulus = derived.modulus(NOISE.length, ARCH.n_params)
    g = Genome(7, derived.offsets(7, kids, modulus), (0.002,) * m, tuple(kids))
    data = dga.dumps_genome(dga.GenomeFile(g, NOISE, ARCH, ENV))
    back = dga.loads(data)
    assert back.genome == g and back.genome.children == g.children
    fn = lambda: dga.loads(data)  # noqa: E731
    new = best_of(fn)
    new_cpu = CPU[fn]
    k = rice_best_k(kids)  # the parameter the writer chose
    coded = rice_encode(kids, k)
    t, c = time.perf_counter(), time.process_time()
    assert former_rice_decode(coded, k, m) == kids
    assert former_offsets(7, kids, modulus) == g.offsets
    former, former_cpu = time.perf_counter() - t, time.process_time() - c
    fresh = fresh_open(data)
    print(f"derived genome, {m:,} mutations, {len(data):,} bytes (rice:{k}):")
    print(f"  open now {new:.3f} s wall, {new_cpu:.3f} s CPU ({new_cpu / m * 1e6:.2f} us per mutation);"
          f" the former reader's two loops alone {former:.3f} s wall, {former_cpu:.3f} s CPU; {former_cpu / new_cpu:.1f}x")
    print(f"  in a fresh process, as `deepga info` opens it (median of 5): {fresh[0]:.3f} s wall, {fresh[1]:.3f} s CPU"
          f" ({fresh[2]:.3f} s of it the kernel's: page faults for {fresh[3]:,} new pages)")


FRESH = """
import resource, sys, time
from deepga_cli.genome import dga
data = open(sys.argv[1], "rb").read()
r0, t = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
dga.loads(data)
wall, r1 = time.perf_counter() - t, resource.getrusage(resource.RUSAGE_SELF)
print(wall, r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime, r1.ru_stime - r0.ru_stime, r1.ru_minflt - r0.ru_minflt)
"""


def fresh_open(data: bytes) -> tuple[float, float, float, int]:
    """The first open in a new process (wall, CPU, system CPU, page faults): what a command pays, with
    no memory that an earlier open left behind to reuse. Median of 5 processes, by wall time."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp, "long.dga")
        path.write_bytes(data)
        runs = []
        for _ in range(5):
            out = subprocess.run([sys.executable, "-c", FRESH, str(path)], capture_output=True, text=True, check=True,
                                 env={**os.environ, "PYTHONPATH": str(REPO)})
            wall, cpu, system, faults = out.stdout.split()
            runs.append((float(wall), float(cpu), float(system), int(faults)))
    return sorted(runs)[2]


def chain_file(n: int) -> bytes:
    """One chain of n nodes, every node a member (uncompressed header)."""
    base = dga.dumps_population(dga.PopulationFile((Genome(0),), NOISE, ARCH, ENV), deflate=False)
    hlen = struct.unpack_from("<I", base, 12)[0]
    header = json.loads(base[16 : 16 + hlen])
    for a in header["arrays"]:
        a["shape"] = [n]
    parent = np.r_[dga.NO_PARENT, np.arange(n - 1)].astype("<u4")
    body = (parent.tobytes() + np.arange(n, dtype="<u4").tobytes() + np.r_[0.0, np.full(n - 1, 0.01)].astype("<f4").tobytes()
            + np.arange(n, dtype="<u4").tobytes())
    raw = json.dumps(header).encode()
    out = struct.pack("<8sHBBI", dga.MAGIC, 1, 2, 0, len(raw)) + raw + body
    return out + hashlib.sha256(out).digest()


def chain_case(n: int) -> None:
    data = chain_file(n)
    new = best_of(lambda: dga.loads(data))
    pop = dga.loads(data)
    one = best_of(lambda: pop.genomes[-1], 1)
    small = max(2, n // 10)
    small_pop = dga.loads(chain_file(small))
    t = time.perf_counter()
    expanded = list(small_pop.genomes)  # what the former reader did while reading
    eager_small = time.perf_counter() - t
    assert len(expanded[-1]) == small - 1
    eager = eager_small * (n / small) ** 2  # quadratic: sum of path lengths
    print(f"population, one chain of {n:,} nodes, each a member, {len(data):,} bytes:")
    print(f"  open now {new:.3f} s, then the deepest member {one:.3f} s; expanding every member (the former reader)"
          f" {eager_small:.2f} s at {small:,} nodes, so ~{eager:.0f} s at {n:,}; {eager / new:.0f}x")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutations", type=int, default=1_000_000)
    ap.add_argument("--nodes", type=int, default=20_000)
    args = ap.parse_args(argv)
    derived_case(args.mutations)
    chain_case(args.nodes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
