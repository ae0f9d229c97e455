"""Image Hard Maze steps per second: the background forward against the dense one, a naive loop and its floor.

The Image Hard Maze's frames are the bare maze but for the robot's disk, so
`BackgroundPolicy` recomputes only the first-layer windows the robot touches
and takes the others from the background's response (computed once per
individual). Its outputs are the dense `BatchedPolicy`'s bit for bit (checked
here on every timed step). Printed side by side, for 128 slots of `conv-tiny`
(the `image-hard-maze-small` preset's net, one observation per individual):

  - the naive baseline: one ordinary torch module per individual (`module_from_flat`), called in a loop;
  - the dense forward (`BatchedPolicy`, all 100 windows of every observation);
  - the background forward, its foreground rectangles included;
  - its floor: the layers after the first alone (the same GEMMs on the same inputs, which bit-exactness
    requires), i.e. what is left if the first layer cost nothing;
  - the env step, and forward + step for both forwards: a run's speed.

Run: ``python benchmarks/maze_forward.py`` (about half a minute, one torch thread, as the workers play).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout, installed or not
from deepga_cli.envs.maze import MazeSlots
from deepga_cli.policies.registry import build_architecture
from deepga_cli.policies.sparse import BackgroundPolicy
from deepga_cli.policies.torch_net import ACTIVATIONS, BatchedPolicy, module_from_flat


def per_call(fn, calls: int) -> float:
    """Process seconds per call (one core, so steal on a shared machine does not count)."""
    fn()
    start = time.process_time()
    for _ in range(calls):
        fn()
    return (time.process_time() - start) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--slots", type=int, default=128, help="episodes in play, one individual each")
    parser.add_argument("--steps", type=int, default=40, help="timed steps of a running episode")
    args = parser.parse_args()
    torch.set_num_threads(1)
    n = args.slots
    slots = MazeSlots("image-hard-maze", n)
    arch = build_architecture("conv-tiny", slots.obs_shape, 2)
    dense, sparse = BatchedPolicy(arch), BackgroundPolicy(arch, slots.background)
    w = torch.randn(n, arch.n_params, generator=torch.Generator().manual_seed(0)) * 0.05
    base = sparse.base(w)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.5, 0.5, (args.steps + 10, n, 2)).astype(np.float32)
    obs = slots.reset_slots(np.arange(n), np.zeros(n, np.int64))
    for a in actions[:10]:  # past the zero frames of the reset
        obs, *_ = slots.step(a)
    print(f"conv-tiny ({arch.n_params:,} parameters), {n} slots, {args.steps} steps of running episodes, 1 thread; "
          f"least rows whose bits agree (0: none): {sparse.least_rows()}")

    modules = [module_from_flat(arch, w[k].numpy()) for k in range(min(n, 16))]
    t = {"naive": 0.0, "dense": 0.0, "background": 0.0, "floor": 0.0, "step": 0.0}
    first = sparse._steps[0]
    same = True
    with torch.inference_mode():
        for a in actions[10:]:
            x = torch.from_numpy(obs).view(n, 1, *slots.obs_shape)
            t["naive"] += per_call(lambda: [m(x[k, :, ...].float().div(255.0)) for k, m in enumerate(modules)], 2) * n / len(modules)
            t["dense"] += per_call(lambda: dense.act(w, x), 3)
            t["background"] += per_call(lambda: sparse.act(w, x, foreground=slots.foreground(np.arange(n)), base=base), 3)
            h1 = ACTIVATIONS[first.act](base.clone()).view(n, 1, *first.out_hw, first.units)
            t["floor"] += per_call(lambda: sparse._forward(w, h1, start=1), 3)
            same &= torch.equal(sparse.act(w, x, foreground=slots.foreground(np.arange(n)), base=base), dense.act(w, x))
            t0 = time.process_time()
            obs, *_ = slots.step(a)
            t["step"] += time.process_time() - t0
    ms = {k: 1e3 * v / args.steps for k, v in t.items()}
    print(f"  same bits as the dense forward on every step: {'yes' if same else 'NO'}; "
          f"touched-window calls {sparse.counts['touched']}, dense fallbacks {sparse.counts['dense']}")
    for name, label in [("naive", "naive: a torch module per individual"), ("dense", "dense BatchedPolicy"),
                        ("background", "background forward (+ foreground)"), ("floor", "floor: layers after the first")]:
        print(f"  {label:<40} {ms[name]:8.2f} ms per step of {n} slots   {n / ms[name] * 1e3:10,.0f} forwards/s")
    print(f"  env step                                 {ms['step']:8.2f} ms")
    print(f"  background vs dense: {ms['dense'] / ms['background']:.2f}x faster; vs naive: "
          f"{ms['naive'] / ms['background']:.1f}x; at {ms['floor'] / ms['background']:.0%} of the floor's speed")
    run_dense, run_bg = ms["dense"] + ms["step"], ms["background"] + ms["step"]
    print(f"  forward + env step: dense {run_dense:.2f} ms, background {run_bg:.2f} ms -> "
          f"{run_dense / run_bg:.2f}x the frames per second")


if __name__ == "__main__":
    main()
