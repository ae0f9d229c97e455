"""Game frames per second of `AtariSlots` (ale-py's C++ vector env) vs `SnapshotSlots`, random actions, refills.

Every finished episode is replaced at once by a new seeded one, as the
evaluator does, so the figure includes the per-episode reset: `AtariSlots`
reloads the ROM (ale-py: ~0.2-0.3 s of CPU each), `SnapshotSlots` restores a
snapshot (Such et al. 2018, Sec. 4.1: the 30 random no-ops). Printed for each,
side by side: the overall rate, the rate of stepping alone, the reset cost
per episode in seconds and in game frames of stepping; `AtariSlots` with
--threads threads and with 1 thread (SnapshotSlots always runs in 1 thread:
one process per core is how the evaluator uses the cores), then the ratio,
and the naive baseline (one episode at a time in a one-slot instance,
`play_episode`) on the same machine in the same run.

    python benchmarks/env_speed.py [--game Frostbite] [--slots 64] [--threads 2] [--seconds 20]

Random play ends episodes early (Frostbite ~1,500-2,500 frames), which is
the worst case for the reset cost; an evolved agent's episodes are longer.
On a slow or busy machine 64 slots may see no episode end in --seconds:
``--max-frames 2000`` (about a random Frostbite episode) makes the refills,
and so the difference between the two classes, show.
Other jobs on the machine distort the wall-clock figures: the load average is
printed before and after, and frames per CPU second (all threads) alongside.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

try:
    import deepga_cli  # noqa: F401
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from deepga_cli.envs import env_info, resolve_env  # noqa: E402
from deepga_cli.envs.atari.snapshot import SnapshotSlots  # noqa: E402
from deepga_cli.envs.atari import AtariSlots, play_episode  # noqa: E402


def vector_rate(cls, spec, n_slots, threads, seconds, max_frames):
    """Fill all slots of a `cls`, then run refilled slots for `seconds`; return the timings as a dict."""
    t0 = time.perf_counter()
    slots = cls(spec, n_slots, max_frames=max_frames, num_threads=threads)
    build = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    seeds = iter(range(10**9))
    t0 = time.perf_counter()
    slots.reset_slots(np.arange(n_slots), np.array([next(seeds) for _ in range(n_slots)]))
    fill = time.perf_counter() - t0
    reset_s = step_s = 0.0
    frames = episodes = 0
    cpu0 = time.process_time()
    while reset_s + step_s < seconds:
        t = time.perf_counter()
        _, _, done, used = slots.step(rng.integers(0, slots.n_actions, n_slots))
        step_s += time.perf_counter() - t
        frames += int(used.sum())
        if done.any():
            ended = np.flatnonzero(done)
            episodes += ended.size
            t = time.perf_counter()
            slots.reset_slots(ended, np.array([next(seeds) for _ in ended]))
            reset_s += time.perf_counter() - t
    cpu = time.process_time() - cpu0  # all threads' CPU time: robust to other jobs stealing the cores
    slots.close()
    return dict(build=build, fill=fill, frames=frames, step_s=step_s, reset_s=reset_s, episodes=episodes, cpu=cpu)


def naive_rate(spec, episodes, max_frames):
    """One episode at a time, random actions: (frames, seconds)."""
    rng = np.random.default_rng(1)
    n_actions = env_info(spec).n_outputs
    t = time.perf_counter()
    frames = sum(play_episode(spec, 10**6 + i, lambda obs: int(rng.integers(n_actions)), max_frames).total_frames
                 for i in range(episodes))
    return frames, time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--game", default="Frostbite")
    parser.add_argument("--slots", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--max-frames", type=int, default=20_000)
    parser.add_argument("--naive-episodes", type=int, default=4)
    args = parser.parse_args()
    spec = resolve_env(args.game)
    print(f"{spec.id}, {args.slots} slots, {args.threads} threads, {os.cpu_count()} cores;"
          f" load average before: {os.getloadavg()[0]:.2f}")
    results = {}
    for name, cls, threads in (("AtariSlots", AtariSlots, args.threads), ("AtariSlots", AtariSlots, 1),
                               ("SnapshotSlots", SnapshotSlots, 1)):
        if (name, threads) in results:
            continue
        r = vector_rate(cls, spec, args.slots, threads, args.seconds, args.max_frames)
        total = r["step_s"] + r["reset_s"]
        r["rate"], step_rate = r["frames"] / total, r["frames"] / r["step_s"]
        per_reset = r["reset_s"] / max(r["episodes"], 1)
        results[name, threads] = r
        print(f"{name}, {threads} thread(s), load average {os.getloadavg()[0]:.2f}:")
        print(f"  build {r['build']:.1f} s (each slot's ROM loaded, serially);"
              f" first fill {r['fill']:.2f} s ({r['fill'] / args.slots:.4f} s per slot)")
        print(f"  then {total:.0f} s of play: {r['rate']:,.0f} game frames/s with refills ({r['frames']:,} frames,"
              f" {r['episodes']} episodes refilled); {r['frames'] / r['cpu']:,.0f} frames per CPU second")
        print(f"  stepping alone {step_rate:,.0f} frames/s; refills took {r['reset_s'] / total:.1%} of the time,"
              f" {per_reset * 1e3:.2f} ms each = {per_reset * step_rate:,.1f} frames of stepping")
    snap = results["SnapshotSlots", 1]
    print("side by side, game frames/s with refills (per CPU second):")
    for (name, threads), r in results.items():
        print(f"  {name:13s} {threads} thread(s): {r['rate']:9,.0f} ({r['frames'] / r['cpu']:,.0f}/CPU s);"
              f" SnapshotSlots / this = {snap['rate'] / r['rate']:.2f}x"
              f" ({(snap['frames'] / snap['cpu']) / (r['frames'] / r['cpu']):.2f}x per CPU second)")
    rate = snap["rate"]
    if args.naive_episodes:
        n_frames, n_s = naive_rate(spec, args.naive_episodes, args.max_frames)
        print(f"  naive one-at-a-time play_episode: {n_frames / n_s:,.0f} frames/s"
              f" ({args.naive_episodes} episodes); SnapshotSlots / naive = {rate / (n_frames / n_s):.2f}x")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
