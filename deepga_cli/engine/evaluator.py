"""Evaluators: play episodes inline, in worker processes or on Ray; one interface, the same results.

Every evaluator has ``play(episodes, parents, stop) -> iterator of results``:
it takes work items (`worker.Episode`: a genome, or fixed weights, with a
reset seed) and yields each finished episode's result ``(key, return, frames,
behaviour)`` as soon as it is done, in the order episodes end; ``evaluate(tasks,
parents)`` collects a strategy phase's outcomes from it. Behind every
evaluator is one `EpisodeRunner`, inline or one per worker; which worker plays
an episode never changes its outcome. `stop` (a `threading.Event`) ends the
iteration early: the episodes not yet reported are abandoned, and the
evaluator plays nothing more until `close`.

Only seeds cross process boundaries (`wire`; docs/design.md, invariant 3): workers rebuild weights from
the shared memory-mapped noise table. Workers pull small chunks of episodes
from one queue, so a slow worker never holds up the others. A worker never
outlives its driver: it ignores Ctrl-C (the driver decides when to stop), and
it dies with the driver whatever signal ends it (`watch_parent`).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import signal
import threading
import traceback

import numpy as np
import torch

from deepga_cli.engine.calibrate import cache_dir_of
from deepga_cli.engine.lifetime import watch_parent
from deepga_cli.engine.strategies import Outcome, Task
from deepga_cli.engine.wire import decode_wire, encode_items
from deepga_cli.engine.worker import Episode, EpisodeRunner, play_rows
from deepga_cli.errors import DeepgaError
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseIdentity, NoiseTable

POLL_S = 0.2  # how often a waiting driver looks at its stop flag and its workers


class EvaluatorError(DeepgaError):
    """A worker failed; the message carries its traceback's last line."""


class Interrupted(Exception):
    """Raised inside an episode runner to abandon its episodes (a stop was requested)."""


def episodes_of(tasks: list[Task], phase: int | None = None) -> list[Episode]:
    """One work item per episode of `tasks`, keyed ``(task, episode)`` (or ``(phase, task, episode)``)."""
    out = []
    for t, task in enumerate(tasks):
        several = len(task.seeds) > 1
        for e, seed in enumerate(task.seeds):
            out.append(Episode((t, e) if phase is None else (phase, t, e), task.genome, seed, several))
    return out


def assemble(tasks: list[Task], results: dict) -> list[Outcome]:
    """Outcomes in task order from ``{(task, episode): (return, frames, behavior)}``."""
    out = []
    for t, task in enumerate(tasks):
        eps = [results[(t, e)] for e in range(len(task.seeds))]
        behaviors = None if eps[0][2] is None else tuple(b for _, _, b in eps)
        out.append(Outcome(tuple(r for r, _, _ in eps), tuple(f for _, f, _ in eps), behaviors))
    return out


class WorkerSetup:
    """Everything a worker needs to build its runner (picklable: names and seeds, or the one fixed net)."""

    def __init__(self, env_spec, arch: Architecture, noise_path: str | None, noise: NoiseIdentity | None,
                 n_slots: int, max_frames: int, device: str = "cpu", obs_norm=None, group: int = 8,
                 weights: np.ndarray | None = None, obs_stats: bool = False, min_rows: int = 1):
        self.env_spec, self.arch_json, self.noise_path = env_spec, arch.to_json(), noise_path
        self.noise_json = None if noise is None else noise.to_json()
        self.n_slots, self.max_frames = n_slots, max_frames
        self.device, self.obs_norm, self.group = device, obs_norm, group
        self.weights = None if weights is None else np.ascontiguousarray(weights, dtype=np.float32)  # `("w",)` items
        self.obs_stats, self.min_rows = obs_stats, min_rows  # see `EpisodeRunner`

    def runner(self, table: NoiseTable | None = None) -> EpisodeRunner:
        if table is None and self.noise_path is not None:
            table = NoiseTable.open_file(self.noise_path)
            table.require(NoiseIdentity.from_json(self.noise_json), "run")
        return EpisodeRunner(self.env_spec, Architecture.from_json(self.arch_json), table, self.n_slots,
                             self.max_frames, self.device, self.obs_norm, self.group,
                             obs_stats=self.obs_stats, min_rows=self.min_rows)


class Evaluator:
    """The interface: `play` streams results, `evaluate` collects a phase's outcomes, `close` frees the workers."""

    def play(self, episodes: list[Episode], parents: list[Genome], stop: threading.Event | None = None):
        raise NotImplementedError

    def evaluate(self, tasks: list[Task], parents: list[Genome]) -> list[Outcome]:
        """Play every episode of `tasks` and return their outcomes in task order."""
        results = {r[0]: r[1:] for r in self.play(episodes_of(tasks), parents)}
        return assemble(tasks, results)

    def close(self) -> None:
        pass


class InlineEvaluator(Evaluator):
    """Plays everything in this process (one worker, no start-up cost).

    `on_step(slots)`, if given, is called after every step of the env slots (`deepga eval --record` takes
    its video frames there).
    """

    def __init__(self, setup: WorkerSetup, table: NoiseTable | None = None, on_step=None):
        torch.set_num_threads(1)  # one thread per worker: results never depend on thread count
        self.setup, self.table, self.on_step = setup, table, on_step
        self.runner = setup.runner(table)

    def play(self, episodes, parents, stop=None):
        if self.runner is None:  # the last play was abandoned midway: its slots hold stale episodes
            self.runner = self.setup.runner(self.table)
        self.runner.set_parents(parents)

        def check(slots):
            if stop is not None and stop.is_set():
                raise Interrupted
            if self.on_step is not None:
                self.on_step(slots)

        finished = False
        try:
            yield from self.runner.run(list(episodes), on_step=None if stop is None and self.on_step is None else check)
            finished = True
        except Interrupted:
            pass
        finally:
            if not finished:
                self.runner.close()
                self.runner = None

    def close(self) -> None:
        if self.runner is not None:
            self.runner.close()
            self.runner = None


def _worker_main(wid: int, ppid: int, setup: WorkerSetup, ctrl, tasks_q, results_q) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group; the driver stops us
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    watch_parent(ppid)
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

            def episode(item):
                k, g, s, several = item
                return Episode(k, decode_wire(g, parents, setup.weights), s, several)

            def more():
                chunk = tasks_q.get()
                if chunk is None:
                    return []
                return [episode(item) for item in chunk]

            for item in runner.run([episode(item) for item in first], more):
                results_q.put(("r", wid, [item]))  # at once: the driver reports and checkpoints per episode
            results_q.put(("done", wid))
        runner.close()
    except BaseException as e:  # report, don't hang the driver
        typed = e if isinstance(e, DeepgaError) else None  # a deliberate error (a damaged table) travels as itself
        results_q.put(("error", wid, f"{type(e).__name__}: {e}", traceback.format_exc(), typed))


class ProcessEvaluator(Evaluator):
    """Worker processes sharing the memory-mapped noise table; only seeds travel."""

    def __init__(self, setup: WorkerSetup, n_workers: int, stop: threading.Event | None = None):
        ctx = mp.get_context("spawn")
        self.n, self.group = n_workers, setup.group
        self.rows = play_rows(Architecture.from_json(setup.arch_json), setup.device, setup.n_slots, setup.env_spec,
                              cache_dir_of(setup.noise_path))
        self.played = [0] * n_workers  # episodes each worker has played (load balance)
        self.broken = False  # an abandoned play left work queued: no further play
        self.tasks_q = ctx.Queue()
        self.results_q = ctx.Queue()
        self.ctrls = [ctx.Queue() for _ in range(n_workers)]
        self.procs = [
            ctx.Process(target=_worker_main, args=(i, os.getpid(), setup, self.ctrls[i], self.tasks_q, self.results_q),
                        daemon=True)
            for i in range(n_workers)
        ]
        # Workers start with Ctrl-C blocked (the mask survives exec), so one pressed while they import torch
        # cannot kill them before they ignore it.
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            for p in self.procs:
                p.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        try:
            ready = 0
            while ready < n_workers:
                msg = self._get(stop)
                if msg is None:  # stopped while the workers start: they are not waited for
                    self.broken = True
                    break
                if msg[0] == "ready":
                    ready += 1
        except BaseException:
            self.close()
            raise

    def _get(self, stop: threading.Event | None = None):
        """The next message from the workers; None once `stop` is set."""
        while True:
            if stop is not None and stop.is_set():
                return None
            try:
                msg = self.results_q.get(timeout=POLL_S)
            except queue.Empty:
                dead = [p for p in self.procs if not p.is_alive()]
                if dead and not (stop is not None and stop.is_set()):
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

    def play(self, episodes, parents, stop=None):
        if self.broken:
            raise EvaluatorError("this evaluator's last play was abandoned midway; start a new one")
        episodes = list(episodes)
        wire_parents, items = encode_items(episodes, parents)
        # Each worker starts with an equal contiguous share of what it can play at once (a greedy pull would
        # let the first worker take a small phase, e.g. elite re-evaluation, while the others idle); the rest
        # is pulled one row's worth (a genome's episodes, up to `group`) at a time by whichever worker has room.
        unit = max(1, min(self.group, _longest_run(episodes)))
        first = min(len(items), self.n * self.rows * unit)
        share = -(-first // self.n)
        for w, c in enumerate(self.ctrls):
            c.put((wire_parents, items[w * share : min((w + 1) * share, first)]))
        items = items[first:]
        for i in range(0, len(items), unit):
            self.tasks_q.put(items[i : i + unit])
        for _ in range(self.n):
            self.tasks_q.put(None)
        done, finished = 0, False
        try:
            while done < self.n:
                msg = self._get(stop)
                if msg is None:
                    return
                if msg[0] == "r":
                    self.played[msg[1]] += len(msg[2])
                    yield from msg[2]
                elif msg[0] == "done":
                    done += 1
            finished = True
        finally:
            if not finished:
                self.broken = True
                self._kill()

    def _kill(self) -> None:
        for p in self.procs:
            if p.is_alive():
                p.kill()
        for p in self.procs:
            p.join(timeout=5)

    def close(self) -> None:
        if not self.broken:
            for c in self.ctrls:
                try:
                    c.put(None)
                except (OSError, ValueError):
                    pass
            for p in self.procs:
                p.join(timeout=5)
        self._kill()
        for q in [self.tasks_q, self.results_q, *self.ctrls]:
            q.cancel_join_thread()  # a queue the dead workers never drained must not hold up the driver's exit
            q.close()


def _longest_run(episodes: list[Episode]) -> int:
    """The most consecutive episodes of one genome (a task's episodes), at least 1."""
    best = run = 0
    prev = object()
    for e in episodes:
        same = e.genome is prev or (isinstance(e.genome, Genome) and isinstance(prev, Genome) and e.genome == prev)
        run = run + 1 if same else 1
        best = max(best, run)
        prev = e.genome
    return max(best, 1)
