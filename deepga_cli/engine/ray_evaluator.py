"""Evaluation on a Ray cluster: one actor per CPU, only seeds out and returns back (paper Sec. 3.1: 720 cores).

`RayEvaluator` has the interface of the local evaluators (`play(episodes,
parents, stop)` streaming results, `evaluate(tasks, parents)`, `close()`) and
gives the same outcomes, since an episode's result depends only on (genome,
reset seed); results stream back a chunk at a time.  Each actor holds an
`EpisodeRunner` (env slots, parent cache) over the node's noise table, which
every node builds once from its spec into its own cache folder and maps
read-only (actors on a node share it in the page cache; the SHA-256 the build
computes must match the run's).  Per generation the parents' seed lists go
once to each actor, then chunks of ``(key, encode(genome), reset seed, several)``
items; results come back as ``(key, return, frames, behaviour)`` (`wire`).  The driver
keeps selection and checkpoints. Actors are owned by the driver: Ray ends them
when the driver's process ends, however it ends.

Faults cost time, not results: a chunk whose actor dies (process killed, node
lost) is queued again and played by another actor; a replacement actor is
started wherever the cluster has a free CPU, and CPUs that join the cluster
get actors at the next `evaluate`.  Actors run with Ray's defaults
``max_restarts=0, max_task_retries=0`` (at-most-once, in submission order), so
the driver alone decides what is redone.

Security: a Ray cluster runs whatever code its clients send, so deepga
connects only to the address it is given and opens no port of its own.  Keep
the cluster on loopback or a private network, never reachable from the
internet, with Ray's token authentication on: the same token on every node
and the driver (``RAY_AUTH_TOKEN`` or ``~/.ray/auth_token``; Ray 2.60's
``ray start`` turns authentication on when it finds one, so create it first
with ``ray get-auth-token --generate``).
"""

from __future__ import annotations

import fcntl
import logging
import math
import re
import socket
import time
from collections import Counter, deque
from contextlib import contextmanager
from pathlib import Path

import torch

from deepga_cli.engine.evaluator import POLL_S, Evaluator, EvaluatorError, WorkerSetup
from deepga_cli.engine.wire import decode_wire, encode_items
from deepga_cli.engine.worker import Episode
from deepga_cli.errors import ClusterError, DependencyMissingError
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseIdentity, NoiseTable, default_cache_dir

IN_FLIGHT = 2  # chunks queued per actor, so an actor never waits a round trip between chunks
CHUNKS_PER_ACTOR = 4  # a generation is cut into about this many chunks per actor, for load balance
TABLE_MODES = ("build", "object-store")
START_GRACE_S = 10.0  # after the first actor is up, how long to wait for the others before playing


def import_ray():
    """The `ray` module, or one clear line naming the pip extra."""
    try:
        import ray
    except ImportError:
        raise DependencyMissingError(
            "evaluating on a Ray cluster needs the ray package, which is not installed;"
            " install it with pip install 'deepga[ray]'"
        ) from None
    return ray


def _host_port(address: str) -> tuple[str, int]:
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ClusterError(f"Ray address {address!r} is not HOST:PORT or 'auto'; use e.g. --ray 127.0.0.1:6379")
    return host.strip("[]"), int(port)


def connect(address: str, timeout_s: float = 5.0):
    """Connect this process to the Ray cluster at `address` ("auto" or HOST:PORT); returns (ray, owned).

    A process already connected (``ray.init`` called by the caller) keeps its
    connection and `owned` is False.
    """
    ray = import_ray()
    if ray.is_initialized():
        return ray, False
    if address != "auto":
        host, port = _host_port(address)
        try:  # Ray itself retries an unreachable address for minutes; fail in seconds instead
            socket.create_connection((host, port), timeout=timeout_s).close()
        except OSError as e:
            raise ClusterError(
                f"cannot reach the Ray cluster at {address} ({e.strerror or e}); start its head with"
                f" `ray start --head --port {port}` there, or fix the address"
            ) from None
    try:
        ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
    except (ConnectionError, RuntimeError, ValueError) as e:
        cause = f"{e}: {e.__cause__}" if e.__cause__ else str(e)
        raise ClusterError(
            f"cannot connect to the Ray cluster at {address} ({cause.splitlines()[0]}); check that it runs"
            " (`ray status`) and that this machine has the cluster's token (RAY_AUTH_MODE=token and"
            " RAY_AUTH_TOKEN or ~/.ray/auth_token, as on the nodes)"
        ) from None
    return ray, True


@contextmanager
def _file_lock(path: Path):
    """An exclusive lock on `path` (created if missing): one table build per node at a time."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def node_table(identity: NoiseIdentity, cache_dir=None, data=None) -> NoiseTable:
    """The run's table on this node: `data` (the driver's NoiseTable) from the object store, else built or mapped from the node's cache."""
    if data is not None:
        table = data  # unpickled with no block verified: this actor checks each block it reads
    else:
        folder = Path(cache_dir or default_cache_dir())
        with _file_lock(folder / "noise" / (identity.spec.filename + ".lock")):
            table = NoiseTable.open(identity.spec, folder)
    table.require(identity, "run")
    return table


class Player:
    """The actor: one EpisodeRunner over the node's table, decoding offspring from the current parents."""

    def __init__(self, setup: WorkerSetup, cache_dir, data):
        torch.set_num_threads(1)  # one thread per actor, as in the local workers
        table = None if setup.noise_json is None else node_table(NoiseIdentity.from_json(setup.noise_json), cache_dir, data)
        self.runner = setup.runner(table)
        self.weights = setup.weights  # fixed weights (`deepga eval net.h5`), or None
        self.generation, self.parents = -1, []

    def ready(self) -> str:
        import ray

        return ray.get_runtime_context().get_node_id()

    def set_parents(self, generation: int, wire: list) -> None:
        self.generation = generation
        self.parents = [decode_wire(m, []) for m in wire]
        self.runner.set_parents(self.parents)

    def play(self, generation: int, chunk: list) -> list:
        if generation != self.generation:  # cannot happen with in-order actor tasks; guard all the same
            raise RuntimeError(f"chunk of generation {generation} reached an actor at generation {self.generation}")
        return list(self.runner.run([Episode(k, decode_wire(g, self.parents, self.weights), s, several)
                                     for k, g, s, several in chunk]))


class _Actor:
    """The driver's record of one actor."""

    def __init__(self, handle, ready_ref):
        self.handle, self.ready_ref = handle, ready_ref
        self.node: str | None = None  # set once the actor has started
        self.alive = True
        self.generation = -1  # the last generation whose parents it was sent
        self.in_flight = 0  # chunks sent and not yet answered


class RayEvaluator(Evaluator):
    """Plays a strategy's tasks on Ray actors, one per cluster CPU (or GPU); only seeds travel.

    Args:
        setup: what every actor needs to build its runner (names and seeds only).
        address: the cluster, "auto" or HOST:PORT (the head's GCS port, 6379 by default).
        n_actors: actors to run; None = one per CPU of the cluster (one per GPU if
            ``setup.device == "cuda"``), counted again at every `evaluate`.
        cache_dir: the noise cache folder on every node; None = each node's own default.
        table_mode: "build": each node builds (once) or maps its cached table;
            "object-store": the driver puts its table into Ray's object store and
            actors map it from there (`table` or ``setup.noise_path``).
        table: the driver's open table, for "object-store".
        chunk: episodes per actor task; None = sized to the generation and cluster.
        stall_s: how long to wait with no progress (no actor alive, no result) before ClusterError.

    Example:
        >>> ev = RayEvaluator(setup, "127.0.0.1:6379")
        >>> outcomes = ev.evaluate(strategy.ask(), strategy.parents)
        >>> ev.close()
    """

    def __init__(self, setup: WorkerSetup, address: str, n_actors: int | None = None, cache_dir=None,
                 table_mode: str = "build", table: NoiseTable | None = None, chunk: int | None = None,
                 stall_s: float = 300.0):
        if table_mode not in TABLE_MODES:
            raise ValueError(f"table_mode must be one of {TABLE_MODES}, got {table_mode!r}")
        self.ray, self._owned = connect(address)
        self.address, self.setup, self.n_actors = address, setup, n_actors
        self.cache_dir = None if cache_dir is None else str(cache_dir)
        self.chunk, self.stall_s = chunk, stall_s
        self.gpu = setup.device != "cpu"
        remote = self.ray.remote(num_cpus=1, num_gpus=1 if self.gpu else 0, max_restarts=0, max_task_retries=0)
        self._cls = remote(Player)
        self._data_ref = None
        if table_mode == "object-store" and setup.noise_path is not None:
            table = table if table is not None else NoiseTable.open_file(Path(setup.noise_path))
            self._data_ref = self.ray.put(table)  # the array travels zero-copy, with its block digests
        self.actors: list[_Actor] = []
        self._starting: dict = {}  # ready ref -> actor not yet started
        self.generation = 0
        self.stats = {"chunks": 0, "redone": 0, "deaths": 0, "started": 0, "wait_s": 0.0, "nodes": Counter()}
        try:
            self._grow()
            self._await_start()
        except BaseException:
            self.close()
            raise

    # --- actors ---

    def _target(self) -> int:
        if self.n_actors:
            return self.n_actors
        return int(self.ray.cluster_resources().get("GPU" if self.gpu else "CPU", 0))

    def _grow(self) -> None:
        """Start actors until there are as many as the cluster offers (new nodes included)."""
        target = self._target()
        for ref in list(self._starting)[: max(0, len(self.actors) - target)]:  # the cluster shrank
            self._remove(self._starting[ref])
        for _ in range(target - len(self.actors)):
            handle = self._cls.remote(self.setup, self.cache_dir, self._data_ref)
            a = _Actor(handle, handle.ready.remote())
            self.actors.append(a)
            self._starting[a.ready_ref] = a
            self.stats["started"] += 1

    def _await_start(self) -> None:
        """Wait for the actors to start, so that set-up errors surface here, not mid-run.

        Returns when all have started, or when some have and no other started
        for `START_GRACE_S` (the rest join `evaluate` when they are up).
        """
        deadline = time.monotonic() + self.stall_s
        last = time.monotonic()
        while self._starting and time.monotonic() < deadline:
            if self._ready() and time.monotonic() - last > START_GRACE_S:
                break
            done, _ = self.ray.wait(list(self._starting), num_returns=len(self._starting), timeout=1.0)
            for ref in done:
                self._started(ref)
                last = time.monotonic()
            if not self.actors:
                self._grow()
        if not self._ready():
            raise ClusterError(self._stalled("no Ray actor started"))

    def _ready(self) -> list[_Actor]:
        return [a for a in self.actors if a.node is not None]

    def _started(self, ref) -> _Actor | None:
        """Take an actor's start-up answer: the actor now ready, or None if it died starting."""
        a = self._starting.pop(ref)
        try:
            a.node = self.ray.get(ref)
        except self.ray.exceptions.RayActorError as e:
            if e.actor_init_failed:  # the same set-up would fail on every node: a user error, not a fault
                raise ClusterError(f"a Ray actor could not start on the cluster at {self.address}: "
                                   f"{_last_line(str(e))}") from None
            self._remove(a)
            self.stats["deaths"] += 1
            return None
        return a

    def _remove(self, a: _Actor) -> None:
        a.alive = False
        self._starting.pop(a.ready_ref, None)
        self.actors.remove(a)
        self.ray.kill(a.handle)

    def _stalled(self, what: str) -> str:
        return (f"{what} within {self.stall_s:.0f} s on the Ray cluster at {self.address}"
                f" ({self._target()} {'GPUs' if self.gpu else 'CPUs'} offered, {len(self._ready())} actors up);"
                " check `ray status`, then `deepga resume` the run")

    def nodes(self) -> list[str]:
        """The node id of every started actor."""
        return [a.node for a in self._ready()]

    # --- evaluation ---

    def _chunk_size(self, n_items: int) -> int:
        if self.chunk:
            return self.chunk
        per = math.ceil(n_items / (CHUNKS_PER_ACTOR * max(1, self._target())))
        return max(1, min(per, 2 * self.setup.n_slots))

    def play(self, episodes, parents: list[Genome], stop=None):
        ray = self.ray
        self._grow()
        self.generation += 1
        wire_parents, items = encode_items(list(episodes), parents)
        parents_ref = ray.put(wire_parents)
        size = self._chunk_size(len(items))
        chunks = [items[i : i + size] for i in range(0, len(items), size)]
        todo = deque(range(len(chunks)))  # chunk indices not yet sent (or to be sent again)
        # One entry per place an actor has for a chunk, round robin: every actor's first place before any second.
        free = deque(a for k in range(IN_FLIGHT) for a in self._ready() if a.in_flight <= k)
        running: dict = {}  # result ref -> (actor, chunk index)
        done: set[int] = set()
        deaths = 0
        while len(done) < len(chunks):
            while todo and free:
                a = free.popleft()
                if not a.alive:
                    continue
                if a.generation != self.generation:  # the parents go once per actor and generation
                    a.handle.set_parents.remote(self.generation, parents_ref)
                    a.generation = self.generation
                c = todo.popleft()
                running[a.handle.play.remote(self.generation, chunks[c])] = (a, c)
                a.in_flight += 1
            if not running and not self._starting:  # every actor is gone
                self._grow()
                if not self.actors:
                    self._wait_for_cpus()
                continue
            t0 = time.perf_counter()
            ready = []
            while not ready and time.perf_counter() - t0 < self.stall_s:  # in short waits, to see a stop at once
                if stop is not None and stop.is_set():
                    self._abandon(running)
                    return
                ready, rest = ray.wait([*running, *self._starting], num_returns=1, timeout=POLL_S)
            if ready and rest:
                ready += ray.wait(rest, num_returns=len(rest), timeout=0)[0]
            self.stats["wait_s"] += time.perf_counter() - t0
            if not ready:
                raise ClusterError(self._stalled("no result came back"))
            for ref in ready:
                if ref in self._starting:
                    a = self._started(ref)
                    if a is not None:
                        free.extend([a] * IN_FLIGHT)
                    continue
                if ref not in running:  # an answer of an actor dropped meanwhile
                    continue
                a, c = running.pop(ref)
                a.in_flight -= 1
                try:
                    out = ray.get(ref)
                except ray.exceptions.RayActorError:  # the actor or its node died: redo its chunks elsewhere
                    deaths += 1
                    if deaths > 2 * max(2, self._target()):
                        raise ClusterError(self._stalled(f"Ray actors died {deaths} times in one generation"
                                                         " and no chunk could be finished")) from None
                    self._lost(a, c, running, todo, done)
                    continue
                except ray.exceptions.RayTaskError as e:
                    raise EvaluatorError(f"a Ray actor failed while playing episodes: {_last_line(str(e))}") from None
                free.append(a)
                if c not in done:
                    done.add(c)
                    self.stats["nodes"][a.node] += 1
                    yield from out
        self.stats["chunks"] += len(chunks)

    def _abandon(self, running: dict) -> None:
        """A stop mid-play: forget what the actors still play (their answers are never read; `close` ends them)."""
        for a, _ in running.values():
            a.in_flight -= 1
        running.clear()

    def _lost(self, a: _Actor, c: int, running: dict, todo: deque, done: set) -> None:
        """Actor `a` died with chunk `c` (and maybe others) unanswered: queue them again, start a replacement."""
        if a.alive:
            self._remove(a)
            self.stats["deaths"] += 1
        lost = [c]
        for r, (b, c2) in list(running.items()):
            if b is a:
                del running[r]
                lost.append(c2)
        for c2 in lost:
            if c2 not in done:
                todo.appendleft(c2)
                self.stats["redone"] += 1
        self._grow()

    def _wait_for_cpus(self) -> None:
        """No actor left: wait (up to `stall_s`) for the cluster to offer a CPU again."""
        deadline = time.monotonic() + self.stall_s
        while not self.actors:
            if time.monotonic() > deadline:
                raise ClusterError(self._stalled("no CPU became free"))
            time.sleep(1.0)
            self._grow()

    def close(self) -> None:
        for a in self.actors:
            try:
                self.ray.kill(a.handle)
            except Exception:  # the actor or the whole cluster may be gone already
                pass
        self.actors = []
        if self._owned and self.ray.is_initialized():
            self.ray.shutdown()


def _last_line(text: str) -> str:
    """The last line of a remote traceback, without the exception's module path."""
    lines = [line.strip() for line in text.strip().splitlines() if line.strip()]
    return re.sub(r"^(?:\w+\.)+(\w+: )", r"\1", lines[-1]) if lines else text


def make_ray_evaluator(setup: WorkerSetup, address: str, workers: int = 0, cache_dir=None,
                       table: NoiseTable | None = None, table_mode: str = "build") -> RayEvaluator:
    """The evaluator `train --ray ADDRESS` uses: `workers` actors (0 = one per cluster CPU)."""
    return RayEvaluator(setup, address, n_actors=workers or None, cache_dir=cache_dir, table_mode=table_mode,
                        table=table)
