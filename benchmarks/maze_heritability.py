"""How heritable a Hard Maze behaviour is: where Gaussian mutants of one genome end, against where it ends.

Novelty search builds on offspring that end near their parent; if a mutation
of power sigma sends the robot anywhere, selecting novel parents gains little.
For the genome RUN/elite.dga (or --genome), this plays the genome and
--mutants copies with theta + sigma * N(0, I) (the distribution of the GA's
mutation; drawn from a seeded numpy Generator, not the noise table) for each
sigma, one 400-step episode each, and prints the median and mean distance
from the parent's final (x, y) and the share of mutants ending within 10 of it.

    python benchmarks/maze_heritability.py runs/image-maze-small/ns-seed0 [--sigmas 0.005,0.01,0.02,0.05]

About a minute for 4 x 24 mutants of conv-tiny on the Image Hard Maze on one core.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from deepga_cli.envs.maze import GAMES, MazeSlots
from deepga_cli.genome import dga
from deepga_cli.genome.decode import decode
from deepga_cli.genome.noise import open_for
from deepga_cli.policies.torch_net import BatchedPolicy, obs_to_input


def final_positions(policy: BatchedPolicy, game: str, weights: np.ndarray) -> np.ndarray:
    """(K, 2): the final (x, y) of one episode per weight row, all K played side by side."""
    k = len(weights)
    slots = MazeSlots(game, k)
    obs = slots.reset_slots(np.arange(k), np.arange(k))
    w = torch.from_numpy(np.ascontiguousarray(weights, dtype=np.float32))
    while slots.active.any():
        actions = policy.act(w, obs_to_input(obs)[:, None])[:, 0].numpy()
        obs, _, _, _ = slots.step(actions)
    return slots.behaviors(np.arange(k))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a Hard Maze run folder (its elite.dga is used)")
    ap.add_argument("--genome", type=Path, default=None, help="another .dga genome of that run's environment")
    ap.add_argument("--sigmas", default="0.005,0.01,0.02,0.05")
    ap.add_argument("--mutants", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache-dir", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    path = args.genome or args.run / "elite.dga"
    gf = dga.read_genome(path)
    theta = decode(gf.genome, gf.arch, open_for(gf.noise, args.cache_dir))
    config = json.loads((args.run / "config.json").read_text())["config"]
    game = GAMES[config["env"]]
    policy = BatchedPolicy(gf.arch)
    parent = final_positions(policy, game, np.stack([theta, theta]))[0]  # two rows: the batched path
    print(f"{path}: {gf.arch.name}, {theta.size:,} parameters, on {config['env']}; ends at {parent.round(1).tolist()}")
    rng = np.random.default_rng(args.seed)
    for sigma in (float(s) for s in args.sigmas.split(",")):
        noise = rng.standard_normal((args.mutants, theta.size), dtype=np.float32)
        ends = final_positions(policy, game, theta[None] + np.float32(sigma) * noise)
        dist = np.hypot(*(ends - parent).T)
        print(f"sigma {sigma:g}: {args.mutants} mutants end {np.median(dist):.1f} (median), {dist.mean():.1f} (mean)"
              f" from the parent's end; within 10 of it: {np.mean(dist < 10):.0%}")


if __name__ == "__main__":
    main()
