"""Forwards per second of the batched per-individual policy on CPU, against its limits.

Prints, for the paper's 4M-parameter `atari-large` net and the 1.7M `nature-dqn`,
the rate of `BatchedPolicy` with K = 1, 8 and 32 individuals per call (M = 1
observation each; one row with M = 4), a loop of ordinary single-network torch
modules (the naive baseline), the grouped-convolution alternative, and the
"weight-stream limit": a forward with M = 1 reads its individual's whole weight
vector, so forwards/s <= memory read bandwidth / (4 * n_params). Bandwidth is
measured in the same run (torch sum over 1 GiB, larger than the caches); a row
with M = 4 reads the weights once for 4 forwards and may pass the limit.

A population of 32 steps in lockstep, so every row cycles through the same 32
distinct weight vectors (512 MiB for atari-large): weights stream from memory
as in a real run and no row enjoys a cache-hot single network.

Run: ``python benchmarks/forward.py`` (about a minute; ``--threads 1`` for the
per-process rate of a multi-process evaluator).
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout, installed or not
from deepga_cli.policies.registry import atari_large, nature_dqn
from deepga_cli.policies.torch_net import BatchedPolicy, _plan, module_from_flat

POPULATION = 32


def best_time(fn, seconds: float, min_trials: int = 3) -> float:
    """Best wall time of one call over repeated trials (robust to a noisy, shared machine)."""
    fn()
    best, start, trials = float("inf"), time.perf_counter(), 0
    while trials < min_trials or time.perf_counter() - start < seconds:
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
        trials += 1
    return best


def read_bandwidth(seconds: float) -> float:
    """Memory read bandwidth in bytes/s: torch sum of a 1 GiB float32 array."""
    big = torch.ones(1 << 28)
    return big.numel() * 4 / best_time(big.sum, seconds)


def grouped_conv_forward(steps, weights: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
    """The alternative: NCHW grouped conv (groups = K) with permuted weights, then bmm."""
    K, M = obs.shape[:2]
    x = obs.permute(1, 0, 4, 2, 3).reshape(M, K * obs.shape[-1], *obs.shape[2:4])  # (M, K*C, H, W)
    for st in steps:
        w = weights[:, st.w_off : st.w_off + st.w_size]
        b = weights[:, st.b_off : st.b_off + st.units]
        if st.kind == "conv":
            kh, kw, ci, co = st.w_shape
            wt = w.view(K, kh, kw, ci, co).permute(0, 4, 3, 1, 2).reshape(K * co, ci, kh, kw)
            top, bottom, left, right = st.pads
            x = F.conv2d(F.pad(x, (left, right, top, bottom)), wt, b.reshape(-1), stride=st.stride, groups=K)
        else:
            if x.dim() == 4:  # (M, K*C, H, W) -> (K, M, H*W*C): the (H, W, C) flatten
                x = x.view(M, K, -1, *x.shape[2:]).permute(1, 0, 3, 4, 2).reshape(K, M, -1)
            x = torch.baddbmm(b.unsqueeze(1), x, w.view(K, *st.w_shape))
        if st.act == "relu":
            x = torch.relu_(x)
    return x


def bench_arch(arch, seconds: float) -> list[tuple[str, int, int, float]]:
    """Rows (method, K, M, forwards/s) for one architecture; a forward is one observation."""
    gen = torch.Generator().manual_seed(0)
    weights = torch.randn(POPULATION, arch.n_params, generator=gen) * 0.01
    obs = torch.rand(POPULATION, 4, *arch.input_shape, generator=gen)
    policy, steps = BatchedPolicy(arch), _plan(arch)

    def sweep(fn, K, M):
        """Time one pass of the whole population in calls of K individuals x M observations."""

        def run():
            for s in range(0, POPULATION, K):
                fn(weights[s : s + K], obs[s : s + K, :M])

        return POPULATION * M / best_time(run, seconds)

    rows = []
    with torch.no_grad():
        for K in (1, 8, 32):
            rows.append(("BatchedPolicy (im2col + bmm)", K, 1, sweep(policy.forward, K, 1)))
        for K in (8, 32):
            rows.append(("grouped conv + bmm (alternative)", K, 1, sweep(partial(grouped_conv_forward, steps), K, 1)))
        rows.append(("BatchedPolicy, 4 observations each", 8, 4, sweep(policy.forward, 8, 4)))
        nets = [module_from_flat(arch, weights[k].numpy()) for k in range(POPULATION)]

        def naive():
            for k in range(POPULATION):
                nets[k](obs[k, :1])

        rows.append(("loop of single nn.Modules (naive)", 1, 1, POPULATION / best_time(naive, seconds)))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    ap.add_argument("--seconds", type=float, default=2.0, help="timing budget per row, seconds")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    bandwidth = read_bandwidth(args.seconds)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; K individuals x M observations per call")
    print(f"memory read bandwidth (torch sum, 1 GiB): {bandwidth / 1e9:.1f} GB/s\n")
    for arch in (atari_large(), nature_dqn()):
        mib = arch.n_params * 4 / 2**20
        limit = bandwidth / (arch.n_params * 4)
        rows = bench_arch(arch, args.seconds)
        naive = rows[-1][3]
        print(f"{arch.name}: {arch.n_params:,} params, {mib:.1f} MiB of weights per individual")
        print(f"  weight-stream limit: {limit:,.0f} forwards/s")
        print(f"  {'method':36s} {'K':>3s} {'M':>2s} {'forwards/s':>11s} {'x naive':>8s} {'/ limit':>8s}")
        for name, K, M, rate in rows:
            print(f"  {name:36s} {K:3d} {M:2d} {rate:11,.0f} {rate / naive:8.2f} {rate / limit:8.2f}")
        print()


if __name__ == "__main__":
    main()
