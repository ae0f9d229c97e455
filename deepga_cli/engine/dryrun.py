"""`deepga train --dry-run`: the resolved config and the frame budget's time, estimated from a short measurement.

The measurement plays the first generation's first offspring, as many as the
evaluator plays at once (workers x slots, at least one), in a scratch folder,
and counts their game frames per second.  The budget's time is the budget
(the frame budget, or the generation limit times the measured frames per
generation, whichever ends first) at that rate.  The first episodes of a run
are short and the late ones long at the same rate, so the estimate is of the
order of the run's time, not its exact length.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass

from deepga_cli.engine import run as run_mod
from deepga_cli.engine.config import RunOptions, TrainConfig
from deepga_cli.engine.backends import default_workers, make_evaluator


@dataclass(frozen=True)
class Estimate:
    """What the short measurement found and what it predicts."""

    config: TrainConfig  # resolved (the env's profile filled in)
    env_id: str
    arch: str
    n_params: int
    episodes: int  # episodes measured
    frames: int  # their game frames
    seconds: float  # wall time of the measurement (after start-up)
    frames_per_generation: float  # population and elite episodes at the measured mean episode length
    budget_frames: int  # frames the run will spend: --frames, or --generations x frames_per_generation if smaller

    @property
    def fps(self) -> float:
        return self.frames / max(self.seconds, 1e-9)

    @property
    def budget_seconds(self) -> float:
        return self.budget_frames / max(self.fps, 1e-9)


def estimate(config: TrainConfig, options: RunOptions = RunOptions(), cache_dir=None, progress=None) -> Estimate:
    """Measure `config`'s speed with `options` on its first offspring; nothing is written outside a scratch folder."""
    with tempfile.TemporaryDirectory(prefix="deepga-dry-run-") as scratch:
        run = run_mod.start(scratch, config, options, cache_dir=cache_dir, progress=progress)
        n = max(1, (options.workers or default_workers()) * options.slots)
        tasks = run.strategy.ask()[:n]
        evaluator = make_evaluator(run_mod.worker_setup(run), options.workers, run.table, options.ray)
        try:
            t0 = time.perf_counter()
            outcomes = evaluator.evaluate(tasks, run.strategy.parents)
            seconds = time.perf_counter() - t0
        finally:
            evaluator.close()
    c = run.config
    episodes = sum(len(o.frames) for o in outcomes)
    frames = sum(sum(o.frames) for o in outcomes)
    per_episode = frames / max(episodes, 1)
    per_generation = per_episode * run.strategy.episodes_in_generation()  # generation 1: no elite to replay
    budget = c.frames if c.generations is None else min(c.frames, int(c.generations * per_generation))
    return Estimate(c, run.env_spec.id, run.arch.name, run.arch.n_params, episodes, frames, seconds, per_generation,
                    budget)
