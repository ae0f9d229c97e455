"""File sizes of the compact encodings, for the paper's 4M-parameter Atari net after 1,000 generations.

The ratio is float32 weights over file bytes, header, preamble and checksum
included (``formats/dga.md``, Compact form): `atari-large` has 4,052,658
parameters, 16.2 MB. Compared, for genomes of 1,000 mutations on the paper's
table (250,000,000 floats, so 28-bit seeds):

- what a run writes (`dga.write`: plain header, provenance in `meta`),
- `compact.compress` with 28-bit seeds (with and without `meta`),
- `compact.compress` of a derived genome (child indices, Rice-coded), next to
  the fixed-width code (every index at the width of the largest) it replaced.

The child indices are drawn like a GA with N = 1,000 and T = 20 makes them: a
parent has ~Binomial(999, 1/20) offspring per generation and an offspring's
index is its rank among them; with probability `--elite-share` the parent
had already been a parent for a geometric number of generations (mean 20),
so its index is larger. Sizes need no noise table; ``--verify`` also decodes
a small net on a small prefix table and checks the weight checksum.

    python benchmarks/compression.py [--mutations 1000] [--elite-share 0.05] [--verify]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

try:
    import deepga_cli  # noqa: F401
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from deepga_cli.genome import compact, derived, dga  # noqa: E402
from deepga_cli.genome.encoding import rice_best_k, rice_bits  # noqa: E402
from deepga_cli.genome.genome import Genome  # noqa: E402
from deepga_cli.genome.noise import GENERATOR, NoiseIdentity, NoiseSpec, NoiseTable  # noqa: E402
from deepga_cli.policies.registry import atari_large, mlp  # noqa: E402

# The paper's table, RandomState(123).randn(250_000_000) as float32 (`deepga noise info` prints this hash).
PAPER = NoiseIdentity(GENERATOR, 123, 250_000_000, "89de6e0b1b4a44ef510ab261ec6484ec6afe9100a6bec7413219454fbb457db2")
ENV = {"id": "ALE/Frostbite-v5", "profile": "deepga-v1"}
META = {"deepga": "0.1.0", "run_id": "3f2a9c81b07d", "generation": 1000, "fitness": 4536.0, "role": "elite",
        "algo": "ga"}  # what `deepga train` writes into elite.dga


def child_indices(rng: np.random.Generator, n: int, population: int, parents: int, elite_share: float) -> list[int]:
    """Child indices of one lineage, as the per-parent offspring counters of a GA make them."""
    out = []
    for _ in range(n):
        before = 0
        if rng.random() < elite_share:  # a parent that survived as elite for a while: its counter kept going
            before = int(rng.binomial(population - 1, 1 / parents, size=int(rng.geometric(1 / 20))).sum())
        this_generation = max(1, int(rng.binomial(population - 1, 1 / parents)))
        out.append(before + int(rng.integers(this_generation)))
    return out


def sigmas_of(n: int, schedule: bool) -> list[float]:
    if not schedule:
        return [0.002] * n
    steps = [(0.005, 3 * n // 10), (0.003, 3 * n // 10)]
    return [s for s, c in steps for _ in range(c)] + [0.002] * (n - sum(c for _, c in steps))


def row(name: str, n_bytes: int, weights: int) -> None:
    print(f"  {name:<44} {n_bytes:>7,} bytes  {weights / n_bytes:>9,.0f}x")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutations", type=int, default=1000)
    ap.add_argument("--population", type=int, default=1000, help="N, offspring per generation")
    ap.add_argument("--parents", type=int, default=20, help="T, truncation size")
    ap.add_argument("--elite-share", type=float, default=0.05, help="share of mutations from a long-lived parent")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--verify", action="store_true", help="also check weight checksums on a small net and table")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    arch = atari_large()
    weights, n = 4 * arch.n_params, args.mutations
    modulus = derived.modulus(PAPER.length, arch.n_params)
    print(f"atari-large: {arch.n_params:,} parameters = {weights:,} bytes of float32; {n:,} mutations;"
          f" table {PAPER.length:,} floats ({dga._seed_bits(PAPER)}-bit seeds)")
    print(f"  (the {n + 1:,} seeds alone: {-(-(n + 1) * 28 // 8):,} bytes, {weights / -(-(n + 1) * 28 // 8):,.0f}x)")
    init = int(rng.integers(modulus))
    for schedule in (False, True):
        sigmas = sigmas_of(n, schedule)
        g = Genome(init, tuple(int(o) for o in rng.integers(modulus, size=n)), tuple(sigmas))
        gf = dga.GenomeFile(g, PAPER, arch, ENV, meta=META)
        runs = len(dga.sigma_runs(g.sigmas))
        print(f"plain genome, sigma {'schedule (' + str(runs) + ' runs)' if schedule else 'constant 0.002'}:")
        row("dga.write (what a run writes)", len(dga.dumps_genome(gf)), weights)
        row("dga.write, header deflated without D1", len(dga.dumps_genome(gf, deflate=True)), weights)
        row("compress, 28-bit seeds, meta kept", len(compact.compress(gf)), weights)
        row("compress, 28-bit seeds, --strip-meta", len(compact.compress(gf, strip_meta=True)), weights)
    children = child_indices(rng, n, args.population, args.parents, args.elite_share)
    d = Genome.derived_root(init)
    for j, s in zip(children, sigmas_of(n, False)):
        d = d.derived_child(j, s, modulus)
    gf = dga.GenomeFile(d, PAPER, arch, ENV, meta=META)
    k = rice_best_k(children)
    width = max(1, max(children).bit_length())
    print(f"derived genome (N={args.population}, T={args.parents}, elite share {args.elite_share}): child indices"
          f" median {int(np.median(children))}, max {max(children):,}; Rice K = {k}: {rice_bits(children, k) / n:.2f}"
          f" bits per mutation (fixed width: {width})")
    row("dga.write (what a run writes)", len(dga.dumps_genome(gf)), weights)
    row("compress, meta kept", len(compact.compress(gf)), weights)
    smallest = len(compact.compress(gf, strip_meta=True))
    row("compress, --strip-meta", smallest, weights)
    fixed = smallest - -(-rice_bits(children, k) // 8) + -(-n * width // 8)
    row(f"same, fixed {width}-bit indices (not the format)", fixed, weights)
    if args.verify:
        table = NoiseTable.in_memory(NoiseSpec(length=1 << 20))
        small = mlp((8,), 4, hidden=(16,))
        m = derived.modulus(len(table), small.n_params)
        d = Genome.derived_root(int(rng.integers(m)))
        for j in children[:200]:
            d = d.derived_child(j, 0.002, m)
        p = Genome(d.init, d.offsets, d.sigmas)
        for g in (d, p):
            small_gf = dga.GenomeFile(g, table.identity, small, ENV, meta=META)
            sha = compact.check_lossless(small_gf, compact.compress(small_gf, strip_meta=True), table)
            print(f"verified ({'derived' if g.children is not None else 'plain'}, 200 mutations, 2^20 table): {sha[:16]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
