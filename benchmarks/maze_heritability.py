"""How heritable a Hard Maze behaviour is: where Gaussian mutants of one genome end, against where it ends.

Novelty search builds on offspring that end near their parent; if a mutation
of power sigma sends the robot anywhere, selecting novel parents gains little.
For the genome RUN/elite.dga (or --genome, or with --parents every parent in
RUN/checkpoint.dga), this plays the genome and --mutants copies with
theta + sigma * N(0, I) (the distribution of the GA's mutation; drawn from a
seeded numpy Generator, not the noise table) for each sigma, one 400-step
episode each, and prints the median and mean distance from the parent's final
(x, y) and the share of mutants ending within 10 of it.

It also prints how the parent drives: the path it covers, the steps a wall
blocks it (it pushes at a non-zero speed and does not move; it still turns),
and how often each output is saturated (|a| >= 0.5, a full turn or full
speed). At top speed (3 units/step) and top turn rate (3 degrees/step) the
robot's turning circle has radius 57, wider than the maze's corridors, so a
bang-bang controller turns its corners by pushing against walls.

    python benchmarks/maze_heritability.py runs/image-maze-small/ns-seed0 [--sigmas 0.005,0.01,0.02,0.05]
    python benchmarks/maze_heritability.py runs/image-maze-small/ns-seed0 --parents --sigmas 0.05

About a minute for 4 x 24 mutants of conv-tiny on the Image Hard Maze on one core.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from deepga_cli.envs.maze import GAMES, SPEED, X, Y, MazeSlots
from deepga_cli.envs.maze.route import REGIONS, region
from deepga_cli.genome import dga
from deepga_cli.genome.decode import decode
from deepga_cli.genome.noise import open_for
from deepga_cli.policies.torch_net import BatchedPolicy, obs_to_input


@dataclass(frozen=True)
class Drive:
    """How K episodes went: where each ended, and how each robot drove."""

    ends: np.ndarray  # (K, 2) final (x, y)
    path: np.ndarray  # (K,) distance covered
    blocked: np.ndarray  # (K,) steps at a non-zero speed without moving: a wall was in the way
    saturated: np.ndarray  # (K, 2) share of steps with |a| >= 0.5 for the turn and the drive output
    reached: np.ndarray  # (K, len(REGIONS)) first step at which it was in region r or beyond, -1: never
    steps: np.ndarray  # (K,) steps played


def play(policy: BatchedPolicy, game: str, weights: np.ndarray) -> Drive:
    """One episode per weight row, all K played side by side."""
    k = len(weights)
    slots = MazeSlots(game, k)
    obs = slots.reset_slots(np.arange(k), np.arange(k))
    w = torch.from_numpy(np.ascontiguousarray(weights, dtype=np.float32))
    path, blocked, saturated = np.zeros(k), np.zeros(k, np.int64), np.zeros((k, 2))
    steps = np.zeros(k, np.int64)
    reached = np.full((k, len(REGIONS)), -1, np.int64)
    while slots.active.any():
        live, before = slots.active, slots.state
        actions = policy.act(w, obs_to_input(obs)[:, None])[:, 0].numpy()
        obs, _, _, _ = slots.step(actions)
        after = slots.state
        moved = np.hypot(after[:, X] - before[:, X], after[:, Y] - before[:, Y])
        path += np.where(live, moved, 0.0)
        blocked += live & (moved == 0.0) & (after[:, SPEED] != 0.0)
        saturated += live[:, None] & (np.abs(actions) >= 0.5)
        steps += live
        first = live[:, None] & (reached < 0) & (region(after[:, X], after[:, Y])[:, None] >= np.arange(len(REGIONS)))
        rows, stages = np.nonzero(first)
        reached[rows, stages] = steps[rows]
    return Drive(slots.behaviors(np.arange(k)), path, blocked, saturated / np.maximum(steps, 1)[:, None], reached, steps)


def _describe(d: Drive, i: int) -> str:
    stages = ", ".join(f"{REGIONS[r]} at step {d.reached[i, r]}" for r in range(2, len(REGIONS)) if d.reached[i, r] >= 0)
    return (f"covers {d.path[i]:.0f} units, blocked by a wall on {d.blocked[i]} of {d.steps[i]} steps, outputs saturated on"
            f" {d.saturated[i, 0]:.0%} (turn) and {d.saturated[i, 1]:.0%} (drive) of them"
            + (f"; reaches the {stages}" if stages else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a Hard Maze run folder (its elite.dga is used)")
    which = ap.add_mutually_exclusive_group()
    which.add_argument("--genome", type=Path, default=None, help="another .dga genome of that run's environment")
    which.add_argument("--parents", action="store_true",
                    help="every genome of RUN/checkpoint.dga (the last parents, the elite, the best) instead")
    ap.add_argument("--sigmas", default="0.005,0.01,0.02,0.05")
    ap.add_argument("--mutants", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache-dir", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    path = args.run / "checkpoint.dga" if args.parents else args.genome or args.run / "elite.dga"
    loaded = dga.read(path)
    genomes = loaded.genomes if isinstance(loaded, dga.PopulationFile) else (loaded.genome,)
    table = open_for(loaded.noise, args.cache_dir)
    config = json.loads((args.run / "config.json").read_text())["config"]
    game = GAMES[config["env"]]
    policy = BatchedPolicy(loaded.arch)
    thetas = np.stack([decode(g, loaded.arch, table) for g in genomes])
    print(f"{path}: {len(genomes)} genome(s) of {loaded.arch.name}, {thetas.shape[1]:,} parameters, on {config['env']}")
    drives = play(policy, game, np.concatenate([thetas, thetas[:1]]))  # at least two rows: the batched path
    rng = np.random.default_rng(args.seed)
    for i, theta in enumerate(thetas):
        parent = drives.ends[i]
        print(f"genome {i}: ends at {parent.round(1).tolist()}; {_describe(drives, i)}")
        for sigma in (float(s) for s in args.sigmas.split(",")):
            noise = rng.standard_normal((args.mutants, theta.size), dtype=np.float32)
            dist = np.hypot(*(play(policy, game, theta[None] + np.float32(sigma) * noise).ends - parent).T)
            print(f"  sigma {sigma:g}: {args.mutants} mutants end {np.median(dist):.1f} (median), {dist.mean():.1f}"
                  f" (mean) from the parent's end; within 10 of it: {np.mean(dist < 10):.0%}")


if __name__ == "__main__":
    main()
