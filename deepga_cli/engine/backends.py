"""Which evaluator plays a run's episodes: this process, worker processes, or Ray actors.

Its own module so that `evaluator` (the interface, inline and process evaluators) and
`ray_evaluator` (which builds on that interface) import in one direction only.
"""

from __future__ import annotations

import threading

from deepga_cli.engine.evaluator import InlineEvaluator, ProcessEvaluator, WorkerSetup
from deepga_cli.engine.ray_evaluator import make_ray_evaluator
from deepga_cli.genome.cpus import available_cpus
from deepga_cli.genome.noise import NoiseTable


def default_workers() -> int:
    """Worker processes when --workers is 0: one per usable CPU."""
    return available_cpus()


def make_evaluator(setup: WorkerSetup, workers: int, table: NoiseTable | None = None, ray_address: str | None = None,
                   stop: threading.Event | None = None):
    """Inline for one worker, processes for more (0 = one per CPU), Ray actors given a cluster address.

    A `stop` set while worker processes start ends the wait for them (the evaluator then plays nothing).
    """
    if ray_address:
        return make_ray_evaluator(setup, ray_address, workers)
    n = workers or default_workers()
    if n == 1:
        return InlineEvaluator(setup, table)
    return ProcessEvaluator(setup, n, stop)
