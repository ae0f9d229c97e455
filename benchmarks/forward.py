"""deepga's per-individual CPU forward against a plain torch module, side by side, layer by layer.

For the paper's 4M-parameter `atari-large` net and the 1.7M `nature-dqn`, one
torch thread (as every evaluation worker runs), one observation per
individual (a training episode's shape):

- the whole forward: `BatchedPolicy` with K individuals in play (K = 1, 2
  and the machine's calibrated choice for Frostbite, `deepga_cli.engine.calibrate`),
  uint8 frames in, actions out, the weights as a worker's lane keeps them
  (in huge pages where offered, `deepga_cli.policies.hugepages`), with the kernel a genome's only episode
  takes (`vector=True`: the big dense layer's non-zero inputs' weight rows summed, `nonzero_sums`, other
  dense layers a matrix-vector product per observation) and, for
  K = 1, the one episodes of a genome played together take (`vector=False`:
  a matrix product of at least 2 rows); against `module_from_flat`'s ordinary
  `nn.Module` with batch 1, the frame scaled to float first, as the naive
  baseline of benchmarks/throughput.py runs it;
- layer by layer: each conv as deepga runs it (NHWC im2col + one MKL GEMM per
  individual) against `nn.Conv2d` (the backend torch picks for it is
  printed: oneDNN "Mkldnn" or its own im2col "Slow2d"), and the big dense
  layer both ways deepga runs it (one row: the sum of the rows of its
  non-zero inputs, about half of them after the ReLU; a GEMM of 2 rows, whose
  bits differ) against `nn.Linear` with batch 1 (MKL's matrix-vector path, on
  the transposed weight), and MKL's matrix-vector product on deepga's layout
  (the vector kernel before results 3), for comparison;
- the bits: deepga's outputs are the same whatever K (checked here), while
  the plain module's differ from them in the last bits (a different kernel:
  printed, not a failure);
- the weight-stream limit: reading one individual's weights once (torch sum
  over the same bytes), the floor of a forward whose weights are not cached.

Timings are CPU time of this process (``time.process_time``), the best of
--rounds rounds taken in turns, so a neighbour's busy minute on a shared
machine costs a round, not a method; the load average and the CPU steal
(time the hypervisor gave other guests, /proc/stat) are printed. A ratio
"module / deepga" >= 1 means deepga's forward is at least as fast.

    python benchmarks/forward.py [--rounds 5] [--seconds 0.3]

``MKL_ENABLE_INSTRUCTIONS=AVX2`` (and ``ONEDNN_MAX_CPU_ISA=AVX2``) in the
environment makes an AVX-512 machine run the kernels an AVX2-only CPU gets.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout, installed or not
from deepga_cli.engine import calibrate  # noqa: E402
from deepga_cli.envs import resolve_env  # noqa: E402
from deepga_cli.policies import hugepages  # noqa: E402
from deepga_cli.policies.registry import atari_large, nature_dqn  # noqa: E402
from deepga_cli.policies.torch_net import BatchedPolicy, conv_layer, module_from_flat, nonzero_sums  # noqa: E402


def cpu_seconds(fn, seconds: float) -> float:
    """CPU seconds of one call: calls for about `seconds` of CPU time, averaged."""
    fn()
    n, t0 = 0, time.process_time()
    while n < 3 or time.process_time() - t0 < seconds:
        fn()
        n += 1
    return (time.process_time() - t0) / n


def timed(methods: dict, rounds: int, seconds: float) -> dict[str, float]:
    """Best CPU seconds per call of each method over `rounds` rounds, methods in turns."""
    best = {name: float("inf") for name in methods}
    for _ in range(rounds):
        for name, fn in methods.items():
            best[name] = min(best[name], cpu_seconds(fn, seconds))
    return best


def _ticks() -> tuple[int, int]:
    try:
        fields = [int(v) for v in open("/proc/stat").readline().split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return sum(fields[:8]), fields[7] if len(fields) > 7 else 0


def _steal(before: tuple[int, int]) -> str:
    total, steal = (now - then for now, then in zip(_ticks(), before))
    return f"{100 * steal / total:.0f}%" if total > 0 else "n/a"


def machine_line() -> str:
    m = calibrate.machine()
    env = " ".join(f"{k}={v}" for k, v in m["env"].items())
    return (f"{m['cpu']}, {m['cores']} usable cores; torch {torch.__version__} (CPU kernels {m['isa']}, MKL "
            f"{'yes' if torch.backends.mkl.is_available() else 'no'}, oneDNN "
            f"{'yes' if torch.backends.mkldnn.is_available() else 'no'}), Python {platform.python_version()}"
            + (f"; {env}" if env else ""))


def whole(arch, rounds: int, seconds: float, rows: int) -> list[tuple[str, float]]:
    """(method, CPU seconds per individual forward) for the whole net, and the bits check."""
    gen = torch.Generator().manual_seed(0)
    ks = sorted({1, 2, rows})
    weights = torch.from_numpy(hugepages.zeros((max(ks), arch.n_params)))  # as a worker's lane keeps them
    weights.normal_(0.0, 0.02, generator=gen)
    frames = torch.randint(0, 256, (max(ks), 1, *arch.input_shape), generator=gen, dtype=torch.uint8)
    policy = BatchedPolicy(arch)
    net = module_from_flat(arch, weights[0].numpy())
    with torch.inference_mode():
        outs = {k: policy(weights[:k], frames[:k], vector=True) for k in ks}
        same = all(torch.equal(outs[k], outs[max(ks)][:k]) for k in ks)
        module_out = net(frames[0].float().div_(255.0))
        methods = {f"deepga, {k} individual{'s' if k > 1 else ''} in play":
                   (lambda k=k: policy.act(weights[:k], frames[:k], vector=True)) for k in ks}
        methods["deepga, 1 individual, matrix kernel (several episodes)"] = \
            lambda: policy.act(weights[:1], frames[:1], vector=False)
        eight = frames[:1].expand(1, 8, *arch.input_shape).contiguous()
        methods["deepga, 8 episodes of 1 individual, matrix kernel"] = lambda: policy.act(weights[:1], eight)
        methods["plain nn.Module, batch 1"] = lambda: int(net(frames[0].float().div_(255.0)).argmax())
        best = timed(methods, rounds, seconds)
    per = [(name + (" (per episode)" if "8 episodes" in name else ""),
            s / (int(name.split(", ")[1].split()[0]) if name.startswith("deepga") else 1)) for name, s in best.items()]
    print(f"  bits: deepga's outputs identical for K = {ks}: {same}; the plain module's identical to deepga's:"
          f" {torch.equal(module_out, outs[1][0])} (max difference {(module_out - outs[1][0]).abs().max():.1e})")
    return per


def layers(arch, rounds: int, seconds: float) -> list[tuple[str, float, float, str]]:
    """(layer, deepga CPU s per individual, plain module CPU s, module's kernel) for every layer, K = 2."""
    K = 2
    gen = torch.Generator().manual_seed(1)
    weights = torch.randn(K, arch.n_params, generator=gen) * 0.02
    net = module_from_flat(arch, weights[0].numpy())
    x = torch.rand(K, *arch.input_shape, generator=gen)
    xm = x[:1].permute(0, 3, 1, 2)
    rows = []
    with torch.inference_mode():
        for (name, layer), step in zip(net.layers.items(), net.steps):
            w = weights[:, step.w_off : step.w_off + step.w_size]
            b = weights[:, step.b_off : step.b_off + step.units].unsqueeze(1)
            if step.kind == "conv":
                top, bottom, left, right = step.pads
                xp = F.pad(xm, (left, right, top, bottom))
                kernel = str(torch._C._select_conv_backend(xp, layer.weight, layer.bias, list(layer.stride),
                                                            list(layer.padding), list(layer.dilation), False,
                                                            [0, 0], 1, None)).split(".")[-1]
                mine = (lambda x=x, w=w, b=b, step=step: conv_layer(x, w, b, step, K))
                theirs = (lambda xp=xp, layer=layer, pads=(left, right, top, bottom), xm=xm: layer(F.pad(xm, pads)))
                nxt, nxm = torch.relu(mine()), torch.relu(theirs())
                label = f"{name} {step.kernel}x{step.kernel}/{step.stride}"
            else:
                flat = x.reshape(K, 1, -1).contiguous()
                two = flat.expand(K, 2, flat.shape[2]).contiguous()
                matrix = (lambda two=two, w=w, b=b, step=step: torch.baddbmm(b, two, w.view(K, *step.w_shape)))
                gemv = (lambda flat=flat, w=w, b=b, step=step: torch.baddbmm(b, flat, w.view(K, *step.w_shape)))
                mine = gemv if not step.nonzero else (
                    lambda flat=flat, w=w, b=b, step=step: nonzero_sums(b, flat, w.view(K, *step.w_shape)))
                xm = xm.permute(0, 2, 3, 1).flatten(1) if xm.dim() == 4 else xm
                theirs = (lambda xm=xm, layer=layer: layer(xm))
                kernel = "GEMV (1 row)"
                nxt, nxm = mine(), theirs()
                label = f"{name} {step.w_shape[0]}x{step.w_shape[1]}"
                extra = {"matrix": matrix} if not step.nonzero else {"matrix": matrix, "gemv": gemv}
                best = timed(extra, rounds, seconds)
                rows.append((label + ", 2-row GEMM (several episodes)", best["matrix"] / K, float("nan"), ""))
                if step.nonzero:
                    rows.append((label + ", MKL's GEMV (before results 3)", best["gemv"] / K, float("nan"), ""))
                    label += f", non-zero rows ({float((flat != 0).float().mean()):.0%} of the inputs)"
            best = timed({"mine": mine, "theirs": theirs}, rounds, seconds)
            rows.append((label, best["mine"] / K, best["theirs"], kernel))
            x, xm = nxt, nxm
            if step.kind == "dense" and len(rows) >= len(arch.layers) - 1:
                break  # the head (512 x outputs) is noise next to the rest
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="rounds taken in turns; each method's best round")
    ap.add_argument("--seconds", type=float, default=0.3, help="CPU seconds per method per round")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {machine_line()}")
    load, ticks = os.getloadavg()[0], _ticks()
    print(f"one torch thread; CPU time of this process; best of {args.rounds} rounds; load average before {load:.2f}")
    for arch in (atari_large(n_outputs=18), nature_dqn(n_outputs=18)):
        rows = calibrate.individuals_in_play(arch, resolve_env("Frostbite"), 16)  # calibrated as Frostbite plays
        print(f"\n{arch.name}: {arch.n_params:,} parameters ({arch.n_params * 4 / 2**20:.1f} MiB),"
              f" {rows} individuals in play per worker on this machine (calibrated, of 16 slots)")
        per = whole(arch, args.rounds, args.seconds, rows)
        module = dict(per)["plain nn.Module, batch 1"]
        big = torch.ones(arch.n_params)
        stream = timed({"read": big.sum}, args.rounds, args.seconds)["read"]
        print(f"  {'whole forward, per individual':56s} {'CPU us':>8s} {'module / this':>14s}")
        for name, s in per:
            print(f"  {name:56s} {s * 1e6:8.0f} {module / s:14.2f}")
        print(f"  {'floor: read the weights once (sum)':56s} {stream * 1e6:8.0f}")
        print(f"  {'layer (deepga K = 2, per individual)':56s} {'deepga us':>9s} {'module us':>9s} {'module / deepga':>15s}"
              f"  module's kernel")
        for label, mine, theirs, kernel in layers(arch, args.rounds, args.seconds):
            if theirs != theirs:  # NaN: a deepga-only row
                print(f"  {label:56s} {mine * 1e6:9.0f}")
                continue
            print(f"  {label:56s} {mine * 1e6:9.0f} {theirs * 1e6:9.0f} {theirs / mine:15.2f}  {kernel}")
    print(f"\nload average after {os.getloadavg()[0]:.2f}; CPU steal during the run {_steal(ticks)}")


if __name__ == "__main__":
    main()
