"""Evaluators: play a strategy's tasks inline or in worker processes; same interface, same results.

Only seeds cross process boundaries (docs/design.md, invariant 3): each generation
the parents are broadcast as seed lists, then every episode travels as a
reference to its parent plus one (offset, sigma) pair and a reset seed; each
worker rebuilds weights from the shared memory-mapped noise table.  Workers
pull small chunks of episodes from one queue, so a slow worker never holds
up the others, and which worker plays an episode never changes its outcome.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import traceback

import torch

from deepga_cli.engine.strategies import Outcome, Task
from deepga_cli.engine.worker import Episode, EpisodeRunner, play_rows
from deepga_cli.errors import DeepgaError
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseIdentity, NoiseTable


class EvaluatorError(DeepgaError):
    """A worker failed; the message carries its traceback's last line."""


def encode(genome: Genome, parent_index: dict) -> tuple:
    """The wire form of a genome: a parent reference plus one mutation where possible."""
    i = parent_index.get(genome)
    if i is not None:
        return ("=", i)
    p = genome.parent
    if p is not None:
        i = parent_index.get(p)
        if i is not None:
            return ("+", i, genome.offsets[-1], genome.sigmas[-1])
    return ("g", genome.init, genome.offsets, genome.sigmas)


def decode_wire(msg: tuple, parents: list[Genome]) -> Genome:
    """Inverse of `encode` given the same parents."""
    if msg[0] == "=":
        return parents[msg[1]]
    if msg[0] == "+":
        return parents[msg[1]].child(msg[2], msg[3])
    return Genome(msg[1], tuple(msg[2]), tuple(msg[3]))


def _episodes(tasks: list[Task]):
    for t, task in enumerate(tasks):
        for e, seed in enumerate(task.seeds):
            yield (t, e), task.genome, seed


def _assemble(tasks: list[Task], results: dict) -> list[Outcome]:
    """Outcomes in task order from ``{(task, episode): (return, frames, behavior)}``."""
    out = []
    for t, task in enumerate(tasks):
        eps = [results[(t, e)] for e in range(len(task.seeds))]
        behaviors = None if eps[0][2] is None else tuple(b for _, _, b in eps)
        out.append(Outcome(tuple(r for r, _, _ in eps), tuple(f for _, f, _ in eps), behaviors))
    return out


class WorkerSetup:
    """Everything a worker needs to build its runner (picklable: names and seeds, no weights)."""

    def __init__(self, env_spec, arch: Architecture, noise_path: str, noise: NoiseIdentity, n_slots: int,
                 max_frames: int, device: str = "cpu", obs_norm=None, group: int = 8):
        self.env_spec, self.arch_json, self.noise_path = env_spec, arch.to_json(), noise_path
        self.noise_json, self.n_slots, self.max_frames = noise.to_json(), n_slots, max_frames
        self.device, self.obs_norm, self.group = device, obs_norm, group

    def runner(self, table: NoiseTable | None = None) -> EpisodeRunner:
        if table is None:
            table = NoiseTable.open_file(self.noise_path)
            table.require(NoiseIdentity.from_json(self.noise_json), "run")
        return EpisodeRunner(self.env_spec, Architecture.from_json(self.arch_json), table, self.n_slots,
                             self.max_frames, self.device, self.obs_norm, self.group)


class InlineEvaluator:
    """Plays everything in this process (one worker, no start-up cost)."""

    def __init__(self, setup: WorkerSetup, table: NoiseTable | None = None):
        torch.set_num_threads(1)  # one thread per worker: results never depend on thread count
        self.runner = setup.runner(table)

    def evaluate(self, tasks: list[Task], parents: list[Genome]) -> list[Outcome]:
        self.runner.set_parents(parents)
        eps = [Episode(k, g, s) for k, g, s in _episodes(tasks)]
        results = {item[0]: item[1:] for item in self.runner.run(eps)}
        return _assemble(tasks, results)

    def close(self) -> None:
        self.runner.close()


def _worker_main(wid: int, setup: WorkerSetup, ctrl, tasks_q, results_q) -> None:
    torch.set_num_threads(1)
    try:
        runner = setup.runner()
        results_q.put(("ready", wid))
        while True:
            msg = ctrl.get()
            if msg is None:
                break
            wire_parents, first = msg
            parents = [decode_wire(m, []) for m in wire_parents]
            runner.set_parents(parents)

            def more():
                chunk = tasks_q.get()
                if chunk is None:
                    return []
                return [Episode(k, decode_wire(g, parents), s) for k, g, s in chunk]

            buf = []
            for item in runner.run([Episode(k, decode_wire(g, parents), s) for k, g, s in first], more):
                buf.append(item)
                if len(buf) >= 16:
                    results_q.put(("r", wid, buf))
                    buf = []
            results_q.put(("r", wid, buf))
            results_q.put(("done", wid))
        runner.close()
    except BaseException as e:  # report, don't hang the driver
        typed = e if isinstance(e, DeepgaError) else None  # a deliberate error (a damaged table) travels as itself
        results_q.put(("error", wid, f"{type(e).__name__}: {e}", traceback.format_exc(), typed))


class ProcessEvaluator:
    """Worker processes sharing the memory-mapped noise table; only seeds travel."""

    def __init__(self, setup: WorkerSetup, n_workers: int):
        ctx = mp.get_context("spawn")
        self.n, self.group = n_workers, setup.group
        self.rows = play_rows(Architecture.from_json(setup.arch_json), setup.device, setup.n_slots)
        self.played = [0] * n_workers  # episodes each worker has played (load balance)
        self.tasks_q = ctx.Queue()
        self.results_q = ctx.Queue()
        self.ctrls = [ctx.Queue() for _ in range(n_workers)]
        self.procs = [
            ctx.Process(target=_worker_main, args=(i, setup, self.ctrls[i], self.tasks_q, self.results_q), daemon=True)
            for i in range(n_workers)
        ]
        for p in self.procs:
            p.start()
        ready = 0
        while ready < n_workers:
            msg = self._get()
            if msg[0] == "ready":
                ready += 1

    def _get(self):
        while True:
            try:
                msg = self.results_q.get(timeout=1.0)
            except queue.Empty:
                dead = [p for p in self.procs if not p.is_alive()]
                if dead:
                    raise EvaluatorError(
                        f"evaluation worker (pid {dead[0].pid}) died with exit code {dead[0].exitcode};"
                        " resume the run with `deepga resume`"
                    ) from None
                continue
            if msg[0] == "error":
                if msg[4] is not None:
                    raise msg[4]
                raise EvaluatorError(f"evaluation worker {msg[1]} failed: {msg[2]}\n{msg[3]}")
            return msg

    def evaluate(self, tasks: list[Task], parents: list[Genome]) -> list[Outcome]:
        index = {g: i for i, g in enumerate(parents)}
        wire_parents = [encode(g, {}) for g in parents]
        items = [(k, encode(g, index), s) for k, g, s in _episodes(tasks)]
        # Each worker starts with an equal contiguous share of what it can play at once (a greedy pull would
        # let the first worker take a small phase, e.g. elite re-evaluation, while the others idle); the rest
        # is pulled one row's worth (a task's episodes, up to `group`) at a time by whichever worker has room.
        unit = max(1, min(self.group, max((len(t.seeds) for t in tasks), default=1)))
        first = min(len(items), self.n * self.rows * unit)
        share = -(-first // self.n)
        for w, c in enumerate(self.ctrls):
            c.put((wire_parents, items[w * share : min((w + 1) * share, first)]))
        items = items[first:]
        for i in range(0, len(items), unit):
            self.tasks_q.put(items[i : i + unit])
        for _ in range(self.n):
            self.tasks_q.put(None)
        results, done = {}, 0
        while done < self.n:
            msg = self._get()
            if msg[0] == "r":
                self.played[msg[1]] += len(msg[2])
                for item in msg[2]:
                    results[item[0]] = item[1:]
            elif msg[0] == "done":
                done += 1
        return _assemble(tasks, results)

    def close(self) -> None:
        for c in self.ctrls:
            try:
                c.put(None)
            except (OSError, ValueError):
                pass
        for p in self.procs:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def make_evaluator(setup: WorkerSetup, workers: int, table: NoiseTable | None = None, ray_address: str | None = None):
    """Inline for one worker, processes for more (0 = one per CPU), Ray actors given a cluster address."""
    if ray_address:
        from deepga_cli.engine.ray_evaluator import make_ray_evaluator

        return make_ray_evaluator(setup, ray_address, workers)
    n = workers or default_workers()
    if n == 1:
        return InlineEvaluator(setup, table)
    return ProcessEvaluator(setup, n)
