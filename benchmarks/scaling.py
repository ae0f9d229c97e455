"""Scaling: game frames/s with 1 and 2 workers locally and on a two-node Ray cluster; driver cost; bytes per offspring.

Four figures, on a cheap workload (Pong, `nature-dqn`, short episodes):

1. frames/s of one generation's offspring (mutations of 20 parents) played by
   `InlineEvaluator` (1 worker), `ProcessEvaluator` (2 workers) and
   `RayEvaluator` on a head + worker node on 127.0.0.1 (1 CPU each), with the
   three checked to give identical outcomes;
2. the driver's share of a Ray generation (time not spent waiting for results
   over the generation's wall time), and the driver-side pieces at the paper's
   population of 1,000 timed one by one: ask, wire encoding, tell, checkpoint;
3. bytes sent per evaluated offspring: the pickled chunks of a generation of
   1,000 over 1,000 (the parents' broadcast, once per actor, apart);
4. with ``--table``, the start-up of the paper's 1 GB table on a node: built
   from its spec into an empty cache, mapped from a warm cache, or put into
   Ray's object store by the driver and read on the other node.

    python benchmarks/scaling.py [--population 48] [--max-frames 400] [--slots 8] [--repeats 2] [--table]

Both "nodes" share this machine's cores, so the Ray figure is a lower bound on
what two real machines give. The load average is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import pickle
import secrets
import shutil
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

try:
    import deepga_cli  # noqa: F401
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from deepga_cli.engine import run as run_mod  # noqa: E402
from deepga_cli.engine.config import RunOptions, TrainConfig  # noqa: E402
from deepga_cli.engine.evaluator import InlineEvaluator, ProcessEvaluator, WorkerSetup, episodes_of  # noqa: E402
from deepga_cli.engine.wire import encode  # noqa: E402
from deepga_cli.engine.ray_evaluator import RayEvaluator  # noqa: E402
from deepga_cli.engine.strategies import Outcome  # noqa: E402
from deepga_cli.genome.noise import PAPER_LENGTH, NoiseSpec, NoiseTable  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


@contextmanager
def loopback_cluster(tmp: Path, object_store_bytes: int):
    """A head and a worker node on 127.0.0.1, one CPU each, token authentication on; this process the driver."""
    (tmp / "ray").mkdir()
    (tmp / "token").write_text(secrets.token_hex(32))
    os.environ.update(HOME=str(tmp), RAY_TMPDIR=str(tmp), RAY_AUTH_MODE="token", RAY_AUTH_TOKEN_PATH=str(tmp / "token"),
                      RAY_USAGE_STATS_ENABLED="0", RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0",
                      PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    import ray
    from ray.cluster_utils import Cluster

    args = dict(num_cpus=1, node_ip_address="127.0.0.1", object_store_memory=object_store_bytes)
    c = Cluster(initialize_head=True, head_node_args=dict(args, temp_dir=str(tmp / "ray"), include_dashboard=False))
    c.add_node(**args, resources={"worker_node": 1})
    ray.init(address=c.address, log_to_driver=False)
    try:
        yield c
    finally:
        ray.shutdown()
        c.shutdown()


def make_run(folder: Path, population: int, max_frames: int, slots: int, cache: Path):
    config = TrainConfig(env="Pong", arch="nature-dqn", population=population, truncation=20, elite_candidates=10,
                         elite_episodes=30, max_episode_frames=max_frames, noise_length=1 << 22, seed=1)
    return run_mod.start(folder, config, RunOptions(workers=1, slots=slots), cache_dir=cache)


def fake(tasks) -> list[Outcome]:
    """Outcomes without playing: distinct returns, so that selection has an order."""
    return [Outcome(tuple(float((i * 7919) % 1000) for _ in t.seeds), tuple(1 for _ in t.seeds))
            for i, t in enumerate(tasks)]


def to_generation_2(run) -> dict:
    """Tell generation 1 invented outcomes (timing each step), so that generation 2 asks for mutations."""
    s, t = run.strategy, {}
    t0 = time.perf_counter()
    tasks = s.ask()
    t["ask"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    s.tell(fake(tasks))
    t["tell (population)"] = time.perf_counter() - t0
    tasks = s.ask()
    t0 = time.perf_counter()
    record = s.tell(fake(tasks))
    t["tell (elite)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_mod._checkpoint(run, dict(record, frames=0, wall_s=0.0, fps=0.0))
    t["checkpoint"] = time.perf_counter() - t0
    return t


def setup_of(run, slots: int) -> WorkerSetup:
    return WorkerSetup(run.env_spec, run.arch, str(run.table.path), run.table.identity, slots,
                       run.config.max_episode_frames)


def timed(ev, tasks, parents) -> tuple[list[Outcome], float]:
    t0 = time.perf_counter()
    out = ev.evaluate(tasks, parents)
    return out, time.perf_counter() - t0


def throughput(args, tmp: Path, cache: Path, cluster) -> tuple[float, float]:
    """Print figure 1; return one worker's frames/s and the mean frames per episode."""
    run = make_run(tmp / "small", args.population, args.max_frames, args.slots, cache)
    to_generation_2(run)
    tasks, parents = run.strategy.ask(), run.strategy.parents
    setup = setup_of(run, args.slots)
    print(f"\n1. {len(tasks)} offspring of {len(parents)} parents, Pong nature-dqn, <= {args.max_frames} frames,"
          f" {args.slots} slots per worker; load average {os.getloadavg()[0]:.2f}")
    rows, ref = [], None
    for name, make in (("inline, 1 worker", lambda: InlineEvaluator(setup, run.table)),
                       ("processes, 2 workers", lambda: ProcessEvaluator(setup, 2)),
                       ("Ray, 2 nodes x 1 CPU", lambda: RayEvaluator(setup, cluster.address, cache_dir=cache))):
        t0 = time.perf_counter()
        ev = make()
        start = time.perf_counter() - t0
        try:
            ev.evaluate(tasks[:4], parents)  # warm up: parents decoded, torch initialised
            dt = float("inf")
            for _ in range(args.repeats):  # the best of a few: other jobs on the machine come and go
                waited = getattr(ev, "stats", {}).get("wait_s", 0.0)
                out, t = timed(ev, tasks, parents)
                if t < dt:
                    dt, wait_s = t, getattr(ev, "stats", {}).get("wait_s", 0.0) - waited
        finally:
            ev.close()
        frames = sum(sum(o.frames) for o in out)
        ref = ref or out
        assert out == ref, f"{name} gave other outcomes than inline"
        rows.append((name, frames / dt, start, dt, wait_s))
    base = rows[0][1]
    for name, fps, start, dt, _ in rows:
        print(f"  {name:22s} {fps:8,.0f} frames/s  ({fps / base:4.2f}x inline; start-up {start:4.1f} s,"
              f" generation {dt:5.2f} s)")
    name, _, _, dt, wait_s = rows[-1]
    driver = dt - wait_s
    print(f"  identical outcomes from all three; Ray driver outside ray.wait: {driver * 1e3:.1f} ms"
          f" = {driver / dt:.2%} of the generation's evaluation")
    return base, sum(sum(o.frames) for o in ref) / sum(len(o.frames) for o in ref)


def driver_at_1000(args, tmp: Path, cache: Path, fps: float, ep_frames: float) -> None:
    run = make_run(tmp / "big", 1000, args.max_frames, args.slots, cache)
    t = to_generation_2(run)
    s = run.strategy
    t0 = time.perf_counter()
    tasks = s.ask()
    t["ask"] = time.perf_counter() - t0
    parents = s.parents
    t0 = time.perf_counter()
    index = {g: i for i, g in enumerate(parents)}
    items = [(e.key, encode(e.genome, index), e.seed) for e in episodes_of(tasks)]
    wire_parents = [encode(g, {}) for g in parents]
    t["encode"] = time.perf_counter() - t0
    sent = {}
    for size in (16, 1):  # RayEvaluator's chunks: 16 episodes with 8 slots and <= 16 actors; 1 on 720 actors
        t0 = time.perf_counter()
        sent[size] = sum(len(pickle.dumps((2, items[i : i + size]), protocol=5)) for i in range(0, len(items), size))
        t[f"pickle (chunks of {size})"] = time.perf_counter() - t0
    total = sum(t.values())
    print(f"\n2. driver-side pieces at N = 1,000 (generation 2: mutations of {len(parents)} parents):")
    for k, v in t.items():
        print(f"  {k:18s} {v * 1e3:8.1f} ms")
    print(f"  {'total':18s} {total * 1e3:8.1f} ms per generation")
    # population + 10 candidates x 30 elite episodes, at figure 1's speed per worker
    for workers, frames in ((2, ep_frames), (720, ep_frames), (720, args.paper_frames)):
        gen_s = (1000 + 10 * 30) * frames / fps / workers
        print(f"  vs. 1,300 episodes of {frames:5,.0f} frames on {workers:3d} workers at {fps:,.0f} frames/s each"
              f" ({gen_s:6.1f} s): driver {total / (total + gen_s):6.2%} of the generation")
    print(f"\n3. wire, for {len(items):,} offspring: {sent[16] / len(items):.1f} bytes per offspring in chunks of 16,"
          f" {sent[1] / len(items):.1f} in chunks of 1 (one item {len(pickle.dumps(items[0], protocol=5))} bytes);"
          f" the parents' broadcast {len(pickle.dumps(wire_parents, protocol=5)):,} bytes per actor per generation")


def table_startup(cluster, tmp: Path) -> None:
    import ray

    spec = NoiseSpec(length=PAPER_LENGTH)
    print(f"\n4. start-up of the {spec.length * 4 / 1e9:.0f} GB table on a node; load average {os.getloadavg()[0]:.2f}")
    cold = tmp / "cold"
    t0 = time.perf_counter()
    table = NoiseTable.open(spec, cold)
    print(f"  build from its spec into an empty cache (SHA-256 while writing): {time.perf_counter() - t0:5.1f} s")
    t0 = time.perf_counter()
    table = NoiseTable.open(spec, cold)
    print(f"  map from a warm cache (size and probe hashes checked):          {time.perf_counter() - t0:5.2f} s")

    @ray.remote(num_cpus=0, resources={"worker_node": 1})
    def touch(data):
        return float(data[:: 1 << 16].sum()), ray.get_runtime_context().get_node_id()

    ray.get(touch.remote(np.zeros(4, np.float32)))  # the worker process started beforehand
    t0 = time.perf_counter()
    ref = ray.put(table.data)
    put = time.perf_counter() - t0
    t0 = time.perf_counter()
    ray.get(touch.remote(ref))
    get = time.perf_counter() - t0
    print(f"  object store: ray.put on the driver {put:4.1f} s + read on the other node {get:4.1f} s"
          f" = {put + get:4.1f} s")
    del ref
    shutil.rmtree(cold, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--population", type=int, default=48, help="offspring in the frames/s generation")
    parser.add_argument("--max-frames", type=int, default=400, help="game frames per episode at most")
    parser.add_argument("--slots", type=int, default=8, help="env slots per worker")
    parser.add_argument("--repeats", type=int, default=2, help="timed generations per evaluator (best kept)")
    parser.add_argument("--paper-frames", type=int, default=5000, help="episode length for the 720-core estimate")
    parser.add_argument("--table", action="store_true", help="also time the 1 GB table's start-up (needs ~4 GB)")
    args = parser.parse_args()
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    tmp = Path(tempfile.mkdtemp(prefix="dgascale", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    try:
        cache = tmp / "cache"
        NoiseTable.open(NoiseSpec(length=1 << 22), cache)
        t0 = time.perf_counter()
        with loopback_cluster(tmp, (1 << 31) if args.table else (200 << 20)) as cluster:
            print(f"(two-node Ray cluster up in {time.perf_counter() - t0:.1f} s)")
            fps, ep_frames = throughput(args, tmp, cache, cluster)
            driver_at_1000(args, tmp, cache, fps, ep_frames)
            if args.table:
                table_startup(cluster, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
