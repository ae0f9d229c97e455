"""deepga from Python: train a run, stop and resume it, inspect and play its best genome, export it, and drive
a strategy's ask/tell in a loop of one's own.

    python examples/python_api.py [--generations 30] [--out runs/python-api]

The defaults are the sensor Hard Maze at a toy size (seconds on a laptop); see docs/python-api.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

import deepga_cli.api as dg


def main(generations: int, out: Path) -> None:
    # 1. Train: a preset with a few changes, the same run folder `deepga train --out` writes.
    config = dg.preset("hard-maze", population=20, truncation=5, generations=generations, seed=1)
    half = max(1, generations // 2)

    def show(record):
        print(f"gen {record['generation']:3d}  frames {record['frames']:8,}  elite {record['elite_score']:8.2f}")

    def show_then_stop(record):
        show(record)
        return record["generation"] < half  # False: stop after this generation (its checkpoint is on disk)

    run = dg.train(config, out, on_generation=show_then_stop, log=["csv"], force=True)
    print(f"stopped at generation {run.strategy.generation}; resuming")
    run = dg.resume(out, on_generation=show, log=["csv"])  # continues to the same result as one unbroken run
    print(f"best elite {run.strategy.best_score:.2f} (generation {run.strategy.best_generation})")

    # 2. The best genome: inspect, decode, evaluate, export.
    best = out / "best.dga"
    info = dg.inspect(best)
    print(f"{best}: {info['n_mutations']} mutations, {info['file_bytes']} bytes for {info['n_params']:,} weights")
    theta = dg.decode(best)
    print(f"decoded {theta.size:,} float32 weights, |theta| = {np.linalg.norm(theta):.3f}")
    scores = dg.evaluate(best, episodes=1)
    print(f"test score {scores.summary()['mean']:.2f}")
    dg.export(best, out / "best.pt")
    net = dg.PolicyNet.from_state_dict(torch.load(out / "best.pt", weights_only=True))  # tensors only: no code runs
    print(f"{out / 'best.pt'} holds a {type(net).__name__} with {sum(p.numel() for p in net.parameters()):,} weights")

    # 3. Ask/tell in one's own loop: the GA's selection and mutation, one's own fitness (here: weights near 0.1).
    own = dg.TrainConfig(env="HardMaze", arch="mlp-small", population=16, truncation=4, elite_candidates=1,
                         elite_episodes=0, noise_length=1 << 22)
    arch = dg.network(own)
    table = dg.noise_table(length=own.noise_length)
    strategy = dg.strategy(own, arch.n_params, len(table))
    for _ in range(3):
        record = None
        while record is None:  # a generation is one ask/tell (two with elite re-evaluation)
            tasks = strategy.ask()
            outcomes = []
            for task in tasks:
                w = dg.decode(task.genome, table, arch=arch)
                fitness = -float(np.mean((w - 0.1) ** 2))
                outcomes.append(dg.Outcome(tuple(fitness for _ in task.seeds), tuple(0 for _ in task.seeds)))
            record = strategy.tell(outcomes)
        print(f"own loop: generation {record['generation']}, elite fitness {record['elite_score']:.5f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=30)
    parser.add_argument("--out", type=Path, default=Path("runs/python-api"))
    args = parser.parse_args()
    main(args.generations, args.out)
