"""The Deep GA on a discrete-action Gymnasium task: generations and frames until the elite solves it.

Trains the simple GA (Such et al. 2018, Sec. 3, Algorithm 1) on CartPole-v1
with the MLP that `deepga train` picks for vector observations, and after
every generation plays the current elite on `--test-episodes` fresh test
episodes; it stops when their mean reaches the env's registered reward
threshold (CartPole-v1: 475, Acrobot-v1: -100) and prints the generation, the
training frames (every env step of training and elite selection) and the
test frames spent on the way.

    python examples/cartpole.py                         # CartPole-v1, threshold 475
    python examples/cartpole.py --env Acrobot-v1        # threshold -100

Any other Gymnasium id with Discrete actions works the same way, and so does
your own env as `--env package.module:EnvId`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium

from deepga_cli.engine import run as run_mod
from deepga_cli.engine.config import RunOptions, TrainConfig
from deepga_cli.engine.evaluate import evaluate
from deepga_cli.genome import dga


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="CartPole-v1")
    p.add_argument("--target", type=float, default=None, help="Test mean to reach [default: the env's reward_threshold].")
    p.add_argument("--population", type=int, default=50, help="N offspring per generation (the elite is the +1).")
    p.add_argument("--truncation", type=int, default=10)
    p.add_argument("--sigma", type=float, default=0.02)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-generations", type=int, default=200)
    p.add_argument("--test-episodes", type=int, default=10)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", type=Path, default=Path("runs/cartpole"))
    p.add_argument("--cache-dir", type=Path, default=None)
    a = p.parse_args()
    target = a.target if a.target is not None else gymnasium.spec(a.env.split(":")[-1]).reward_threshold

    config = TrainConfig(
        env=a.env, arch="mlp", population=a.population, truncation=a.truncation, sigma=a.sigma,
        elite_candidates=5, elite_episodes=5,  # the elite: the best of 5 candidates over 5 more episodes each
        frames=10**12, generations=a.max_generations, max_episode_frames=1000, noise_length=1 << 22, seed=a.seed,
    )
    run = run_mod.start(a.out / f"{a.env.replace(':', '_')}-seed{a.seed}", config, RunOptions(workers=a.workers),
                        force=True, cache_dir=a.cache_dir)
    test_frames, t0 = 0, time.perf_counter()
    for record in run_mod.train(run):
        elite = dga.read_genome(run.folder / "elite.dga")
        scores = evaluate(elite, run.table, a.test_episodes, seed=10**6 + record["generation"], max_frames=1000,
                          workers=a.workers)
        mean = sum(scores.scores) / len(scores.scores)
        test_frames += sum(scores.frames)
        print(f"gen {record['generation']:>4}  training frames {record['frames']:>9,}  train best"
              f" {record['train_best']:>8.1f}  elite {record['elite_score']:>8.1f}  test mean {mean:>8.1f}", flush=True)
        if mean >= target:
            print(f"{a.env}: the elite's {a.test_episodes}-episode test mean {mean:.1f} reached {target:g} at generation"
                  f" {record['generation']}, after {record['frames']:,} training frames (+ {test_frames:,} test"
                  f" frames), {time.perf_counter() - t0:.0f} s; seed {a.seed}, N = {a.population}, T = {a.truncation},"
                  f" sigma = {a.sigma}")
            return
    print(f"{a.env}: not solved in {a.max_generations} generations (target {target:g})")


if __name__ == "__main__":
    main()
