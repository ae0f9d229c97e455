"""What a checkpoint inside a generation costs, and how fast a stopped run exits (issue 24).

Two figures at the paper's Atari set-up (N = 1,000, T = 20, 10 elite
candidates x 30 episodes, the 4M-parameter `atari-large` net):

1. the cost of one mid-generation checkpoint as a fraction of training
   throughput: the driver stops playing (inline) or dispatching (workers)
   while it rewrites checkpoint.dga, once every `--checkpoint-every` seconds,
   so the fraction is (median write time) / (interval). The checkpoint is
   written the way `train` writes it: parents and elite of generation 5
   (offspring of 5 generations of mutations), the results of 1,000 of the
   generation's 1,300 episodes, deflated, fsynced and renamed. Next to it,
   this machine's measured play rate of the same net (game frames/s, one
   worker) says how many episodes one interval holds. Target: <= 1%.
2. the time from SIGINT to exit of `deepga train` with that net while it
   plays (2 workers): one checkpoint write, stopping the workers, exit.
   Target: <= 2 s plus one checkpoint write.

    python benchmarks/checkpoint.py [--every 60] [--repeats 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

try:
    import deepga_cli  # noqa: F401
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from deepga_cli.engine import run as run_mod  # noqa: E402
from deepga_cli.engine.config import RunOptions, TrainConfig  # noqa: E402
from deepga_cli.engine.evaluator import InlineEvaluator, WorkerSetup  # noqa: E402
from deepga_cli.engine.generation import Partial  # noqa: E402
from deepga_cli.engine.strategies import Outcome  # noqa: E402
from deepga_cli.engine.worker import Episode  # noqa: E402
from deepga_cli.genome.genome import Genome  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
NOISE = 1 << 23  # a prefix of the paper's table long enough for the 4M net (built once into the cache)
PAPER = TrainConfig(env="Frostbite", arch="atari-large", population=1000, truncation=20, elite_candidates=10,
                    elite_episodes=30, noise_length=NOISE, seed=1)


def fake_generations(run, n: int, rng) -> None:
    """Advance the strategy `n` generations on made-up returns (selection and mutation as in training)."""
    s = run.strategy
    for _ in range(n):
        record = None
        while record is None:
            tasks = s.ask()
            record = s.tell([Outcome(tuple(rng.normal(100, 30, len(t.seeds))), tuple([2000] * len(t.seeds)))
                             for t in tasks])
        run_mod._checkpoint(run, record.replace(frames=0, wall_s=0.0, fps=0.0))


def checkpoint_cost(folder: Path, cache: str, repeats: int) -> tuple[float, int]:
    run = run_mod.start(folder, PAPER, RunOptions(workers=1), cache_dir=cache)
    rng = np.random.default_rng(0)
    fake_generations(run, 4, rng)
    total = run.strategy.episodes_in_generation()
    run.partial = Partial(run.strategy.generation + 1)
    for i in range(1000):  # 1,000 of the generation's episodes finished
        run.partial.results[(0, i, 0)] = (float(rng.normal(100, 30)), int(rng.integers(100, 20000)), None)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_mod.checkpoint_partial(run, 0.0)
        times.append(time.perf_counter() - t0)
    size = (folder / "checkpoint.dga").stat().st_size
    print(f"checkpoint.dga at N = 1,000 in generation {run.strategy.generation + 1}: 1,000 of {total:,} episodes"
          f" saved, {size:,} bytes; write median {1e3 * statistics.median(times):.1f} ms"
          f" (min {1e3 * min(times):.1f}, max {1e3 * max(times):.1f}) over {repeats}")
    return statistics.median(times), run.arch.n_params


def play_rate(folder: Path, cache: str, seconds: float) -> float:
    """Game frames/s of the 4M net on one worker: mutated individuals, capped episodes."""
    run = run_mod.start(folder, PAPER.replace(max_episode_frames=2000), RunOptions(workers=1), cache_dir=cache,
                        force=True)
    setup = WorkerSetup(run.env_spec, run.arch, str(run.table.path), run.table.identity, 16, 2000)
    ev = InlineEvaluator(setup, run.table)
    parent = Genome(123)
    frames, t0, i = 0, time.perf_counter(), 0
    while time.perf_counter() - t0 < seconds:
        eps = [Episode(i + k, parent.child(1000 + i + k, 0.002), 7 + i + k) for k in range(4)]
        frames += sum(f for _, _, f, _ in ev.play(eps, [parent]))
        i += 4
    dt = time.perf_counter() - t0
    ev.close()
    return frames / dt


def sigint_exit(folder: Path, cache: str, workers: int, wait_s: float) -> tuple[float, int, str]:
    env = dict(os.environ, DEEPGA_CACHE_DIR=cache, PYTHONPATH=str(REPO))
    cmd = [sys.executable, "-m", "deepga_cli", "train", "--env", "Frostbite", "--arch", "atari-large",
           "--population", "1000", "--truncation", "20", "--elite-candidates", "10", "--elite-episodes", "30",
           "--noise-length", str(NOISE), "--seed", "1", "--workers", str(workers), "--test-episodes", "0",
           "--checkpoint-every", "5", "--out", str(folder), "--force"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ckpt = folder / "checkpoint.dga"
    while not ckpt.exists():  # written when training starts; give the workers time to be mid-episode
        time.sleep(0.1)
    time.sleep(wait_s)
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    dt = time.perf_counter() - t0
    line = next((x for x in err.splitlines() if x.startswith("stopped in")), err.strip().splitlines()[-1:])
    return dt, proc.returncode, line


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=float, default=60.0, help="--checkpoint-every of the fraction (s)")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--play-seconds", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--wait", type=float, default=30.0, help="seconds of training before the SIGINT")
    args = ap.parse_args()
    cache = os.environ.get("DEEPGA_CACHE_DIR") or tempfile.mkdtemp(prefix="deepga-cache")
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_s, n_params = checkpoint_cost(tmp / "ckpt", cache, args.repeats)
        fps = play_rate(tmp / "play", cache, args.play_seconds)
        print(f"play rate of the {n_params:,}-parameter net on 1 worker: {fps:,.0f} game frames/s"
              f" ({fps * args.every:,.0f} frames per {args.every:g} s interval)")
        print(f"checkpoint cost: {write_s:.4f} s per {args.every:g} s = {100 * write_s / args.every:.3f}% of"
              f" training throughput (target <= 1%)")
        dt, code, line = sigint_exit(tmp / "sig", cache, args.workers, args.wait)
        print(f"SIGINT to exit, {args.wait:g} s into training with {args.workers} workers: {dt:.2f} s, exit code {code}"
              f" (target <= 2 s + one checkpoint write = {2 + write_s:.2f} s); it printed: {line}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
