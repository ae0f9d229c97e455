"""Env steps per second of `MujocoSlots` against a bare Gymnasium env (Such et al. 2018, SI "Humanoid Locomotion").

Printed side by side, in one run on the same cores:
  (a) the bare rate: a plain ``gymnasium.make(id)`` env, ``env.step`` with
      uniform random actions in the action bounds, ``env.reset`` when an
      episode ends; in 1 process, and in 2 processes at once (their summed rate);
  (b) `MujocoSlots`, --slots slots, random actions, a finished slot refilled at once;
  (c) the same slots driven by the GA's forward: `BatchedPolicy.act` of the
      paper's 2 x 256 tanh MLP with a different weight vector per slot
      (fresh initialisations from a small noise table), torch on 1 thread as
      the evaluator's workers run it;
then the ratios (b)/(a) and (c)/(a). The target set for the slots is
(b)/(a) >= 0.8. Episodes of random Humanoid policies end in ~20-40 steps,
so resets are part of every figure.

    python benchmarks/mujoco_speed.py [--env Humanoid-v5] [--slots 32] [--seconds 10]

Other jobs on the machine distort wall-clock figures: the load average is
printed before and after, and steps per CPU second alongside (for 2
processes: their steps over their CPU seconds), which other jobs hardly move.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

try:
    import deepga_cli  # noqa: F401
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from deepga_cli.envs.gym import GymSlots as MujocoSlots  # noqa: E402
from deepga_cli.envs.registry import EnvSpec  # noqa: E402


def bare_rate(env_id: str, seconds: float, seed: int = 0) -> dict:
    """A plain Gymnasium env stepped with random actions for `seconds`: steps, wall and CPU seconds."""
    import gymnasium

    env = gymnasium.make(env_id)
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(4096,) + low.shape).astype(np.float32)
    env.reset(seed=seed)
    steps, episode = 0, seed
    t0, c0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        for _ in range(256):
            _, _, terminated, truncated, _ = env.step(actions[steps % len(actions)])
            steps += 1
            if terminated or truncated:
                episode += 1
                env.reset(seed=episode)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return dict(steps=steps, wall=wall, cpu=cpu)


def slots_rate(spec: EnvSpec, n_slots: int, seconds: float, forward: bool) -> dict:
    """`MujocoSlots` with random actions, or with the batched MLP forward (`forward`), refilled as episodes end."""
    slots = MujocoSlots(spec, n_slots)
    rng = np.random.default_rng(1)
    seeds = iter(range(10**9))
    if forward:
        from deepga_cli.genome.decode import init_params
        from deepga_cli.genome.noise import NoiseSpec, NoiseTable
        from deepga_cli.policies.registry import mlp
        from deepga_cli.policies.torch_net import BatchedPolicy

        arch = mlp(input_shape=slots.obs_shape, n_outputs=slots.n_actions)
        table = NoiseTable.in_memory(NoiseSpec(length=1 << 20))
        offsets = rng.integers(0, len(table) - arch.n_params + 1, size=n_slots)
        weights = torch.from_numpy(np.stack([init_params(arch, table, int(o)) for o in offsets]))
        policy = BatchedPolicy(arch)
        torch.set_num_threads(1)
    low, high = slots._low, slots._high
    obs = slots.reset_slots(np.arange(n_slots), np.array([next(seeds) for _ in range(n_slots)]))
    steps = episodes = 0
    forward_s = 0.0
    t0, c0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        if forward:
            t = time.perf_counter()
            actions = policy.act(weights, torch.from_numpy(obs).unsqueeze(1))[:, 0].numpy()
            forward_s += time.perf_counter() - t
        else:
            actions = rng.uniform(low, high, size=(n_slots, slots.n_actions)).astype(np.float32)
        obs, _, done, frames = slots.step(actions)
        steps += int(frames.sum())
        if done.any():
            ended = np.flatnonzero(done)
            episodes += ended.size
            obs[ended] = slots.reset_slots(ended, np.array([next(seeds) for _ in ended]))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    slots.close()
    return dict(steps=steps, wall=wall, cpu=cpu, episodes=episodes, forward_s=forward_s)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="Humanoid-v5")
    parser.add_argument("--slots", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--no-two-processes", action="store_true", help="skip the 2-process bare figure")
    args = parser.parse_args()
    spec = EnvSpec(args.env, "mujoco", args.env)
    print(f"{args.env}, {args.slots} slots, {args.seconds:g} s each, {os.cpu_count()} cores;"
          f" load average before: {os.getloadavg()[0]:.2f}")
    rows = {}
    bare = bare_rate(args.env, args.seconds)
    rows["(a) bare gymnasium env.step, 1 process"] = bare
    rows["(b) MujocoSlots, random actions"] = slots_rate(spec, args.slots, args.seconds, forward=False)
    rows["(c) MujocoSlots + batched 2x256 MLP forward"] = slots_rate(spec, args.slots, args.seconds, forward=True)
    if not args.no_two_processes:
        with ProcessPoolExecutor(2) as pool:
            parts = list(pool.map(bare_rate, [args.env] * 2, [args.seconds] * 2, [0, 1]))
        rows["(a2) bare gymnasium env.step, 2 processes"] = dict(
            steps=sum(p["steps"] for p in parts), wall=max(p["wall"] for p in parts), cpu=sum(p["cpu"] for p in parts))
    a_rate, a_cpu = bare["steps"] / bare["wall"], bare["steps"] / bare["cpu"]
    print("env steps/s (per CPU second of the process), ratio to (a):")
    for name, r in rows.items():
        rate = r["steps"] / r["wall"]
        per_cpu = f"{r['steps'] / r['cpu']:8,.0f}/CPU s"
        ratio = f"{rate / a_rate:5.2f}x ({r['steps'] / r['cpu'] / a_cpu:.2f}x per CPU s)"
        extra = f"; forward {r['forward_s'] / r['wall']:.0%} of the time" if r.get("forward_s") else ""
        print(f"  {name:46s} {rate:8,.0f} ({per_cpu})  {ratio}{extra}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
