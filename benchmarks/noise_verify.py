"""What verifying the noise table costs, against a full decode of the paper's 4M-parameter Atari net.

Every 1 MiB block of the table is hashed (xxh3-128) and compared with its
build-time digest the first time a process reads it (`NoiseTable.window(s)`).
Issue 20 sets two targets, printed side by side with what they compare to:

1. At most 5% of a full decode: a 1,000-mutation genome of `atari-large`
   (4,052,658 parameters) on the paper's table reads windows covering
   essentially every block, so its first decode in a process verifies the
   whole table once.  Printed: the verification alone (`windows` on a freshly
   opened table) and the first decode on a fresh table, each against the
   decode on a table already verified.
2. At most 1 s per worker process: a fresh process opens the table and
   verifies every block in one thread (what a training worker pays, at most
   once; it usually verifies far less).

    python benchmarks/noise_verify.py [--length 250000000] [--mutations 1000] [--repeats 3]

The table comes from the cache (built first if missing; the paper's takes
about a minute and 1 GB).  With --length shorter than the paper's, both
figures are also extrapolated to 250M values (verification is linear in the
bytes verified, and the decode streams the same volume whatever the length),
and the output says so.  Other jobs on the machine distort the figures: the
load average is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

try:
    import deepga_cli  # noqa: F401
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from deepga_cli.genome.decode import decode  # noqa: E402
from deepga_cli.genome.noise import PAPER_LENGTH, NoiseSpec, NoiseTable  # noqa: E402
from deepga_cli.policies.registry import atari_large  # noqa: E402
from decode import random_genome  # noqa: E402  (benchmarks/decode.py, beside this script)

WORKER = """
import sys, time
from deepga_cli.genome.noise import NoiseTable
t0 = time.perf_counter()
table = NoiseTable.open_file(sys.argv[1])
t1 = time.perf_counter()
table.verify_blocks(threads=1)
print(t1 - t0, time.perf_counter() - t1)
"""


def worker_process(path: Path) -> tuple[float, float]:
    """(open s, verify-every-block s) in a fresh Python process, one thread."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", WORKER, str(path)], capture_output=True, text=True, check=True, env=env)
    opened, verified = map(float, out.stdout.split())
    return opened, verified


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length", type=int, default=PAPER_LENGTH, help="table length (a prefix of the paper's)")
    ap.add_argument("--mutations", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3, help="rounds; each figure is the best over them")
    args = ap.parse_args(argv)

    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    spec = NoiseSpec(length=args.length)
    t0 = time.perf_counter()
    table = NoiseTable.open(spec)
    path = table.path
    print(f"table {spec.short()}: {len(table) * 4 / 1e9:.2f} GB, {table.blocks_verified[1]:,} blocks, ready in"
          f" {time.perf_counter() - t0:.1f} s")
    arch = atari_large(n_outputs=18)
    n = arch.n_params
    rng = np.random.default_rng(0)
    hi = len(table) - n
    genome = random_genome(rng, hi, args.mutations)
    windows = (genome.init,) + genome.offsets
    reference = decode(genome, arch, table)  # warm up, and verifies this table object fully

    t_decode = t_first = t_verify = t_worker = float("inf")
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        decode(genome, arch, table)
        t_decode = min(t_decode, time.perf_counter() - t0)

        fresh = NoiseTable.open_file(path)  # nothing verified yet, as in a new process
        t0 = time.perf_counter()
        first = decode(genome, arch, fresh)
        t_first = min(t_first, time.perf_counter() - t0)
        assert np.array_equal(first.view(np.uint32), reference.view(np.uint32)), "verification changed the weights"

        fresh = NoiseTable.open_file(path)
        t0 = time.perf_counter()
        fresh.windows(windows, n, threads=os.cpu_count() or 1)
        t_verify = min(t_verify, time.perf_counter() - t0)
        verified_blocks = fresh.blocks_verified

        t_worker = min(t_worker, worker_process(path)[1])

    total = table.blocks_verified[1]
    print(f"\n{args.mutations}-mutation genome of atari-large ({n:,} parameters): its windows cover"
          f" {verified_blocks[0]:,} of {total:,} blocks")
    print(f"decode, table already verified   {t_decode:7.3f} s")
    print(f"decode, table freshly opened     {t_first:7.3f} s   +{(t_first - t_decode) / t_decode:6.1%}")
    print(f"verification alone (windows)     {t_verify:7.3f} s   {t_verify / t_decode:6.1%} of the decode   (target <= 5%)")
    print(f"\nworker process: verify all {total:,} blocks, 1 thread   {t_worker:7.3f} s   (target <= 1 s for the paper's table)")
    if args.length < PAPER_LENGTH:
        scale = PAPER_LENGTH / args.length
        covered = 1 - (1 - min(1.0, n / PAPER_LENGTH)) ** (args.mutations + 1)  # windows at uniform offsets
        per_block = t_verify / max(1, verified_blocks[0])
        paper_blocks = -(-PAPER_LENGTH * 4 // table.block_bytes)
        print(f"\nEXTRAPOLATED to the paper's {PAPER_LENGTH:,} values (this run used a {args.length:,}-value prefix):")
        print(f"  verification of the {covered:.1%} of {paper_blocks:,} blocks a {args.mutations}-mutation genome"
              f" covers: {per_block * paper_blocks * covered:.3f} s = {per_block * paper_blocks * covered / t_decode:.1%}"
              " of the decode")
        print(f"  worker process, every block: {t_worker * scale:.3f} s")
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
