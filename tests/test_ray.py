"""Evaluation on a real two-node Ray cluster on loopback: same outcomes and run files as local, faults cost time.

One cluster (head + one worker node, one CPU each) serves the whole module; it
runs with token authentication, its session files, token and home in a
temporary folder, and every address on 127.0.0.1.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import sys
import tempfile
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from deepga_cli.engine import ray_evaluator as rev  # noqa: E402
from deepga_cli.engine import run as run_mod  # noqa: E402
from deepga_cli.engine.config import RunOptions, TrainConfig  # noqa: E402
from deepga_cli.engine.evaluator import InlineEvaluator, WorkerSetup  # noqa: E402
from deepga_cli.errors import ClusterError, DependencyMissingError  # noqa: E402
from deepga_cli.genome.arch import Architecture  # noqa: E402
from deepga_cli.genome.noise import NoiseIdentity  # noqa: E402
from helpers import files, timing_free  # noqa: E402

TINY = TrainConfig(
    env="Frostbite", arch="nature-dqn", population=6, truncation=3, sigma=0.01, elite_candidates=3,
    elite_episodes=2, frames=10**9, generations=2, max_episode_frames=240, noise_length=1 << 22, seed=7,
)
OPTIONS = RunOptions(workers=1, slots=4)
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cluster():
    """A head and a worker node on 127.0.0.1, token authentication on; this process connected as the driver."""
    from ray._private import ray_constants
    from ray._raylet import Config
    from ray.cluster_utils import Cluster

    tmp = Path(tempfile.mkdtemp(prefix="dgaray", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    (tmp / "ray").mkdir()
    (tmp / "token").write_text(secrets.token_hex(32))
    with pytest.MonkeyPatch.context() as mp:
        for k, v in {"HOME": str(tmp), "RAY_TMPDIR": str(tmp), "RAY_AUTH_MODE": "token",
                     "RAY_AUTH_TOKEN_PATH": str(tmp / "token"), "RAY_USAGE_STATS_ENABLED": "0",
                     # Ray swaps 127.0.0.1 for the machine's outward address unless told it is one machine:
                     "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
                     "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}.items():
            mp.setenv(k, v)
        mp.setattr(ray_constants, "ENABLE_RAY_CLUSTER", False)
        Config.initialize("")  # ray was imported before RAY_AUTH_MODE was set: let it read the mode again
        c = Cluster(initialize_head=True, head_node_args=dict(
            num_cpus=1, node_ip_address="127.0.0.1", temp_dir=str(tmp / "ray"), include_dashboard=False))
        c.worker = c.add_node(num_cpus=1, node_ip_address="127.0.0.1")
        ray.init(address=c.address, log_to_driver=False)
        try:
            yield c
        finally:
            ray.shutdown()
            c.shutdown()
            shutil.rmtree(tmp, ignore_errors=True)
    Config.initialize("")


def _setup(run) -> WorkerSetup:
    return WorkerSetup(run.env_spec, run.arch, str(run.table.path), run.table.identity, OPTIONS.slots,
                       run.config.max_episode_frames, OPTIONS.device)


@pytest.fixture(scope="module")
def phases(tmp_path_factory, noise_cache):
    """Two generations played inline: (setup, [(tasks, parents, outcomes) per ask/tell phase])."""
    run = run_mod.start(tmp_path_factory.mktemp("phases") / "run", TINY, OPTIONS, cache_dir=noise_cache)
    setup = _setup(run)
    inline = InlineEvaluator(setup, run.table)
    out = []
    try:
        while run.strategy.generation < 2:
            tasks, parents = run.strategy.ask(), list(run.strategy.parents)
            outcomes = inline.evaluate(tasks, parents)
            out.append((tasks, parents, outcomes))
            run.strategy.tell(outcomes)
    finally:
        inline.close()
    return setup, out


def _replay(ev, phases) -> None:
    for tasks, parents, outcomes in phases:
        assert ev.evaluate(tasks, parents) == outcomes






# Tests with an evaluator of their own come first: the shared one below holds both CPUs until the module ends.


def test_unreachable_address_is_one_clear_line(monkeypatch):
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    with pytest.raises(ClusterError, match=f"cannot reach the Ray cluster at 127.0.0.1:{port}"):
        rev.connect(f"127.0.0.1:{port}", timeout_s=2)
    with pytest.raises(ClusterError, match="HOST:PORT"):
        rev.connect("no-port-here")


def test_missing_ray_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(DependencyMissingError, match=r"deepga\[ray\]"):
        rev.import_ray()


def test_wrong_table_fails_with_one_line(cluster, phases, noise_cache):
    """A set-up error on the nodes (here: a table other than the run's) is one line, not a retry loop."""
    setup, _ = phases
    bad = WorkerSetup(setup.env_spec, Architecture.from_json(setup.arch_json), setup.noise_path,
                      NoiseIdentity.from_json(dict(setup.noise_json, sha256="0" * 64)), 4, 240)
    with pytest.raises(ClusterError, match="could not start.*noise table") as e:
        rev.RayEvaluator(bad, cluster.address, cache_dir=noise_cache, stall_s=600)  # start-up under load can take minutes
    assert "\n" not in str(e.value)


def test_object_store_table_gives_the_same_outcomes(cluster, phases):
    setup, ph = phases
    ev = rev.RayEvaluator(setup, cluster.address, table_mode="object-store")
    try:
        _replay(ev, ph[:2])
        for _ in range(20):  # under load the second node's actor may still be starting: it joins a later call
            if len(set(ev.nodes())) == 2:
                break
            _replay(ev, ph[:1])
        assert len(set(ev.nodes())) == 2
    finally:
        ev.close()


def test_actors_verify_the_object_store_table_they_read(cluster, phases, tmp_path):
    """The driver's table travels unverified: each actor checks the blocks it reads (issue 20)."""
    from deepga_cli.errors import DeepgaError
    from deepga_cli.genome.noise import NoiseTable

    setup, ph = phases
    src = Path(setup.noise_path)
    copy = tmp_path / "noise" / src.name
    copy.parent.mkdir()
    shutil.copy(src.with_suffix(".json"), copy.with_suffix(".json"))
    data = bytearray(src.read_bytes())
    for block in range(0, len(data), 1 << 20):  # damage every 1 MiB block, so whatever an actor reads is damaged
        data[block + 12_345] ^= 0x10
    copy.write_bytes(bytes(data))
    ev = rev.RayEvaluator(setup, cluster.address, table_mode="object-store", table=NoiseTable.open_file(copy))
    try:
        with pytest.raises(DeepgaError, match="do not match the digest recorded when the table was built") as e:
            _replay(ev, ph[:1])
        assert "\n" not in str(e.value)
    finally:
        ev.close()


def test_nodes_build_their_own_table_once(cluster, phases, tmp_path):
    """Nodes without the table build it from its spec into their cache (one build per cache, under a lock)."""
    setup, ph = phases
    ev = rev.RayEvaluator(setup, cluster.address, cache_dir=tmp_path)
    try:
        _replay(ev, ph[:1])
    finally:
        ev.close()
    spec = NoiseIdentity.from_json(setup.noise_json).spec
    meta = json.loads((tmp_path / "noise" / spec.filename).with_suffix(".json").read_text())
    assert meta["sha256"] == setup.noise_json["sha256"]
    assert not list((tmp_path / "noise").glob("*.tmp"))


@pytest.fixture(scope="module")
def shared(cluster, phases, noise_cache):
    """The evaluator `train --ray` builds: one actor per cluster CPU."""
    ev = rev.make_ray_evaluator(phases[0], cluster.address, 0, cache_dir=noise_cache)
    yield ev
    ev.close()


def test_same_outcomes_as_inline_on_both_nodes(shared, phases):
    assert len(shared.actors) == 2 and len(set(shared.nodes())) == 2  # one actor per CPU, one CPU per node
    _replay(shared, phases[1])
    assert len(shared.stats["nodes"]) == 2 and shared.stats["deaths"] == 0


def _at_first_wait(monkeypatch, ev, fault):
    """Run `fault()` the first time the driver waits while every actor has chunks in flight."""
    real_wait, fired = ray.wait, []

    def wait(*a, **kw):
        if not fired and ev._ready() and all(x.in_flight for x in ev._ready()):
            fired.append(fault())
        return real_wait(*a, **kw)

    monkeypatch.setattr(ray, "wait", wait)
    monkeypatch.setattr(ev, "chunk", 1)  # many small chunks: some are surely unfinished
    return fired


def test_killed_actor_costs_time_not_results(shared, phases, monkeypatch):
    deaths, started = shared.stats["deaths"], shared.stats["started"]
    fired = _at_first_wait(monkeypatch, shared, lambda: ray.kill(shared._ready()[0].handle))
    _replay(shared, phases[1])
    assert fired and shared.stats["deaths"] > deaths and shared.stats["redone"] >= 1
    assert shared.stats["started"] > started  # a replacement took the freed CPU


class _Borrowed:
    """The shared evaluator lent to a run, which closes what it is given."""

    def __init__(self, ev):
        self.ev = ev

    def evaluate(self, tasks, parents):
        return self.ev.evaluate(tasks, parents)

    def play(self, episodes, parents, stop=None):
        return self.ev.play(episodes, parents, stop)

    def close(self):
        pass


def test_training_on_ray_writes_the_same_run(shared, tmp_path, noise_cache, monkeypatch):
    local = tmp_path / "local"
    list(run_mod.train(run_mod.start(local, TINY, OPTIONS, cache_dir=noise_cache)))
    monkeypatch.setattr(run_mod, "make_evaluator", lambda *a, **kw: _Borrowed(shared))
    on_ray = tmp_path / "ray"
    records = list(run_mod.train(run_mod.start(on_ray, TINY, OPTIONS, cache_dir=noise_cache)))
    assert len(records) == 2
    assert timing_free(on_ray) == timing_free(local)
    assert files(on_ray) == files(local)


def test_stopped_inside_generations_on_ray_resumes_to_the_same_run(shared, tmp_path, noise_cache, monkeypatch):
    """Stop a Ray run twice mid-generation (generation 1 included); resumes on Ray end as a local run."""
    import threading

    local = tmp_path / "local"
    list(run_mod.train(run_mod.start(local, TINY, OPTIONS, cache_dir=noise_cache)))
    monkeypatch.setattr(run_mod, "make_evaluator", lambda *a, **kw: _Borrowed(shared))
    folder = tmp_path / "ray"
    run = run_mod.start(folder, TINY, OPTIONS, cache_dir=noise_cache)
    for at in (2, 15):  # episodes into the command: in generation 1, then in generation 2's population
        stop, seen = threading.Event(), []

        def progress(p):
            seen.append(p)
            if len(seen) == at:
                stop.set()

        list(run_mod.train(run, progress=progress, stop=stop))
        assert run.stopped is not None and run.stopped.episodes_done >= 1
        run = run_mod.resume(folder, options=OPTIONS, cache_dir=noise_cache)
    list(run_mod.train(run))
    assert timing_free(folder) == timing_free(local)
    assert files(folder) == files(local)


def test_lost_node_costs_time_and_a_new_node_is_used(cluster, shared, phases, monkeypatch):
    """Remove the worker node mid-generation, then add a new one: same outcomes, and the new node gets work."""
    head = ray.get_runtime_context().get_node_id()
    deaths = shared.stats["deaths"]
    fired = _at_first_wait(monkeypatch, shared, lambda: cluster.remove_node(cluster.worker))
    _replay(shared, phases[1][:2])
    assert fired and shared.stats["deaths"] > deaths
    monkeypatch.undo()
    cluster.worker = cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1")
    before = set(shared.stats["nodes"])
    for _ in range(10):  # the new node's actor starts in the background and joins a later generation
        _replay(shared, phases[1][2:])
        if set(shared.stats["nodes"]) - before:
            break
    new = set(shared.stats["nodes"]) - before
    assert new and head not in new


def test_cli_train_and_resume_take_ray(shared, cluster, tmp_path, noise_cache, monkeypatch):
    """`deepga train/resume --ray ADDRESS` reach the Ray evaluator and write the run a local train writes."""
    from click.testing import CliRunner

    from deepga_cli.cli.main import cli

    local = tmp_path / "local"
    list(run_mod.train(run_mod.start(local, TINY, OPTIONS, cache_dir=noise_cache)))
    seen = []

    def make(setup, workers, table=None, ray_address=None, stop=None):
        seen.append(ray_address)
        return _Borrowed(shared)

    monkeypatch.setattr(run_mod, "make_evaluator", make)
    out = tmp_path / "cli"
    args = ["--env", "Frostbite", "--arch", "nature-dqn", "--population", "6", "--truncation", "3", "--sigma", "0.01",
            "--elite-candidates", "3", "--elite-episodes", "2", "--max-episode-frames", "240",
            "--noise-length", str(1 << 22), "--seed", "7", "--workers", "1", "--slots", "4", "--quiet",
            "--cache-dir", str(noise_cache), "--ray", cluster.address]
    r = CliRunner().invoke(cli, ["train", *args, "--generations", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli, ["resume", str(out), "--generations", "2", "--quiet", "--workers", "1", "--slots", "4",
                                 "--cache-dir", str(noise_cache), "--ray", cluster.address])
    assert r.exit_code == 0, r.output
    assert seen == [cluster.address, cluster.address]
    assert files(out) == files(local)
