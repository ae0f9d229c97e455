"""Score a genome the way the paper did: many independent test episodes (paper Sec. 4).

The final score of a run is its best elite's mean over 200 episodes, each
with up to 30 random no-ops, capped at 400,000 game frames (test episodes,
unlike training ones, are not counted against the budget).  Episode seeds
derive from `seed`, so a score is reproducible; workers only change speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deepga_cli.engine.evaluator import WorkerSetup, default_workers, make_evaluator
from deepga_cli.engine.seeding import episode_seeds
from deepga_cli.engine.strategies import Task
from deepga_cli.envs import resolve_env
from deepga_cli.genome.dga import GenomeFile
from deepga_cli.genome.noise import NoiseTable

TEST_MAX_FRAMES = 400_000  # the paper's cap of a final test episode, in game frames


@dataclass(frozen=True)
class Scores:
    """Returns and game frames of each test episode, in episode order."""

    scores: tuple[float, ...]
    frames: tuple[int, ...]
    seed: int
    max_frames: int

    def summary(self) -> dict:
        s = np.asarray(self.scores, dtype=np.float64)
        return {
            "episodes": len(s),
            "scores": list(self.scores),
            "frames": int(sum(self.frames)),
            "episode_frames": list(self.frames),
            "mean": float(s.mean()),
            "median": float(np.median(s)),
            "std": float(s.std()),
            "min": float(s.min()),
            "max": float(s.max()),
            "seed": self.seed,
            "max_frames": self.max_frames,
        }


def evaluate(gf: GenomeFile, table: NoiseTable, episodes: int, seed: int = 0, max_frames: int = TEST_MAX_FRAMES,
             workers: int = 0, slots: int = 16, device: str = "cpu") -> Scores:
    """Play `episodes` test episodes of `gf` in the environment it records."""
    table.require(gf.noise)
    spec = resolve_env(gf.env["id"], profile=gf.env["profile"])
    obs_norm = None if gf.obs_mean is None else (gf.obs_mean, gf.obs_std)
    setup = WorkerSetup(spec, gf.arch, str(table.path), table.identity, min(slots, episodes), max_frames, device, obs_norm)
    task = Task(gf.genome, tuple(episode_seeds(seed, "eval-episode", 0, 0, episodes)))
    evaluator = make_evaluator(setup, min(workers or default_workers(), episodes), table)
    try:
        (outcome,) = evaluator.evaluate([task], [gf.genome])
    finally:
        evaluator.close()
    return Scores(outcome.returns, outcome.frames, seed, max_frames)
