"""Stopping and resuming from inside a generation: identical results, clean exits, no orphaned workers.

In-process tests stop a run (a `threading.Event`, as a signal sets it) or
"kill" it (an exception out of the progress callback, after a checkpoint of
the episodes so far) at chosen episodes, the first generation and the elite
phase included, then resume: the run must end exactly as one never stopped.
Subprocess tests send real SIGINT, SIGTERM and SIGKILL to `deepga train`.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.engine import run as run_mod
from deepga_cli.engine.config import RunOptions, TrainConfig
from deepga_cli.genome import dga
from helpers import files, timing_free

REPO = Path(__file__).resolve().parents[1]
# A GA on the maze with both phases (population, then elite re-evaluation) and behaviours; 14 episodes a generation.
GA = TrainConfig(env="HardMaze", algo="ga", arch="mlp-small", population=8, truncation=3, sigma=0.05,
                 elite_candidates=3, elite_episodes=2, frames=10**9, generations=4, max_episode_frames=400,
                 noise_length=1 << 22, seed=5)
NS = TrainConfig(env="HardMaze", algo="ns", arch="mlp-small", population=10, truncation=3, sigma=0.05,
                 elite_candidates=1, elite_episodes=0, frames=10**9, generations=4, max_episode_frames=400,
                 noise_length=1 << 22, archive_p=0.3, novelty_k=3, seed=3, seed_mode="derived")


class Killed(Exception):
    """Stands for a SIGKILL: the process ends where it is, with whatever checkpoint it last wrote."""


def straight_run(folder, config, cache):
    run = run_mod.start(folder, config, RunOptions(workers=1, slots=4), cache_dir=cache)
    return list(run_mod.train(run))


@pytest.fixture(scope="module", params=["ga", "ns"])
def straight(request, tmp_path_factory, noise_cache):
    config = GA if request.param == "ga" else NS
    folder = tmp_path_factory.mktemp("straight") / "run"
    straight_run(folder, config, noise_cache)
    return config, folder


class Counter:
    """A progress callback that acts at the given run-wide episode numbers, and a clock that ticks per call."""

    def __init__(self, at: dict, stop: threading.Event | None = None):
        self.at, self.stop, self.n, self.t = at, stop, 0, 0.0
        self.seen = []

    def __call__(self, p):
        self.n += 1
        self.seen.append(p)
        what = self.at.get(self.n)
        if what == "stop":
            self.stop.set()
        elif what == "kill":
            raise Killed

    def clock(self):
        self.t += 1.0
        return self.t


def test_stops_inside_generations_resume_to_the_same_run(straight, tmp_path, noise_cache):
    """Stop in generation 1, in an elite phase and at a generation's last episode; each resume plays the rest."""
    config, folder = straight
    part = tmp_path / "part"
    run = run_mod.start(part, config, RunOptions(workers=1, slots=4), cache_dir=noise_cache)
    per_gen = run.strategy.episodes_in_generation()
    stops = [3, 1, per_gen - 1, 2]  # run-wide episode counts after which each successive command is stopped
    for k in stops:
        stop = threading.Event()
        cb = Counter({k: "stop"}, stop)
        list(run_mod.train(run, progress=cb, stop=stop))
        assert run.stopped is not None  # (0 episodes done when the stop came with a generation's last episode)
        saved = dga.read(part / "checkpoint.dga").state.get("partial", {"episodes": 0})["episodes"]
        assert saved == run.stopped.episodes_done
        run = run_mod.resume(part, options=RunOptions(workers=1, slots=4), cache_dir=noise_cache)
        assert len(run.partial.results) == saved
    cb = Counter({})
    list(run_mod.train(run, progress=cb))
    assert run.stopped is None
    assert timing_free(part) == timing_free(folder)
    assert files(part) == files(folder)
    assert (part / "behaviors").is_dir() and sorted(os.listdir(part / "behaviors")) == sorted(os.listdir(folder / "behaviors"))


def test_kills_after_periodic_checkpoints_resume_to_the_same_run(straight, tmp_path, noise_cache):
    """A checkpoint every episode (a fake clock), then a 'kill' mid-generation: resume replays only what is missing."""
    config, folder = straight
    part = tmp_path / "killed"
    run = run_mod.start(part, config, RunOptions(workers=1, slots=4), cache_dir=noise_cache)
    rng = random.Random(4)
    saved = []
    for _ in range(4):
        cb = Counter({rng.randint(2, 12): "kill"})
        with pytest.raises(Killed):
            list(run_mod.train(run, progress=cb, checkpoint_every=1.5, clock=cb.clock))
        run = run_mod.resume(part, options=RunOptions(workers=1, slots=4), cache_dir=noise_cache)
        saved.append(len(run.partial.results))
    assert max(saved) >= 2  # episodes checkpointed before a kill are not played again
    cb = Counter({})
    list(run_mod.train(run, progress=cb))
    total = sum(1 for _ in (folder / "log.jsonl").read_text().splitlines())
    assert total == config.generations
    assert timing_free(part) == timing_free(folder)
    assert files(part) == files(folder)


def test_progress_counts_episodes_of_the_generation_being_played(tmp_path, noise_cache):
    run = run_mod.start(tmp_path / "p", GA.replace(generations=2), RunOptions(workers=1, slots=4), cache_dir=noise_cache)
    cb = Counter({})
    records = list(run_mod.train(run, progress=cb))
    per_gen = GA.population * GA.episodes + GA.elite_candidates * GA.elite_episodes
    assert [p.episodes_done for p in cb.seen] == list(range(1, per_gen + 1)) * 2
    assert [p.generation for p in cb.seen] == [1] * per_gen + [2] * per_gen
    assert [p.phase for p in cb.seen[:per_gen]] == ["population"] * GA.population + ["elite"] * 6
    assert all(p.episodes_total == per_gen for p in cb.seen)
    assert cb.seen[per_gen - 1].generation_frames == records[0]["generation_frames"]
    assert cb.seen[-1].run_frames == records[-1]["frames"]


# --- real signals ---------------------------------------------------------

def _env(cache):
    return dict(os.environ, DEEPGA_CACHE_DIR=str(cache), PYTHONPATH=str(REPO))


def _train_args(folder, workers=1, extra=()):
    return [sys.executable, "-m", "deepga_cli", "train", "--env", "HardMaze", "--algo", "ga", "--arch", "mlp-small",
            "--population", "8", "--truncation", "3", "--sigma", "0.05", "--elite-candidates", "3",
            "--elite-episodes", "2", "--generations", "4", "--max-episode-frames", "400",
            "--noise-length", str(1 << 22), "--seed", "5", "--workers", str(workers), "--slots", "4",
            "--test-episodes", "0", "--out", str(folder), *extra]


def _resume_args(folder, workers=1, extra=()):
    return [sys.executable, "-m", "deepga_cli", "resume", str(folder), "--workers", str(workers), "--slots", "4", *extra]


def _mtime(path: Path) -> int:
    try:
        return path.stat().st_mtime_ns
    except FileNotFoundError:
        return 0


def _wait_for(path: Path, before: int = 0, timeout=120.0):
    """Wait until `path` is written after `before` (its mtime then): the command is training."""
    t0 = time.monotonic()
    while _mtime(path) == before:
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"{path} was never written")
        time.sleep(0.05)


LONG = 12  # generations of the signal tests' runs: long enough that a signal lands inside one on a fast machine


@pytest.fixture(scope="module")
def ga_straight(tmp_path_factory, noise_cache):
    folder = tmp_path_factory.mktemp("ga") / "run"
    straight_run(folder, GA.replace(generations=LONG), noise_cache)
    return folder


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_stops_with_one_line_and_its_exit_code_then_resume_is_identical(sig, code, ga_straight, tmp_path,
                                                                              noise_cache):
    straight = ga_straight
    folder = tmp_path / "sig"
    rng = random.Random(sig)
    proc = subprocess.Popen(_train_args(folder, 2, ["--checkpoint-every", "0.2", "--generations", str(LONG)]),
                            env=_env(noise_cache), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stops, before = 0, 0
    while True:
        _wait_for(folder / "checkpoint.dga", before)
        time.sleep(rng.uniform(0.0, 0.6))
        if proc.poll() is not None:
            break
        t0 = time.monotonic()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
        exit_s = time.monotonic() - t0
        if proc.returncode == 0:  # the run ended before the signal arrived
            break
        assert proc.returncode == code, err
        lines = [line for line in err.splitlines() if line.startswith("stopped in generation")]
        assert len(lines) == 1 and f"continue with: deepga resume {folder}" in lines[0], err
        assert "Traceback" not in err
        assert exit_s < 30
        stops += 1
        before = _mtime(folder / "checkpoint.dga")
        proc = subprocess.Popen(_resume_args(folder, 2, ["--checkpoint-every", "0.2"]), env=_env(noise_cache),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if stops == 2:
            break
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert stops >= 1
    assert timing_free(folder) == timing_free(straight)
    assert files(folder) == files(straight)


def _children(pid: int) -> list[int]:
    """Processes whose parent is `pid` (from /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_no_worker_outlives_the_driver(sig, tmp_path, noise_cache):
    folder = tmp_path / "orphans"
    proc = subprocess.Popen(_train_args(folder, 2, ["--generations", "400"]), env=_env(noise_cache),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(folder / "checkpoint.dga")
    time.sleep(1.0)
    workers = _children(proc.pid)
    assert len(workers) >= 2  # the two workers (and multiprocessing's resource tracker)
    proc.send_signal(sig)
    proc.wait(timeout=60)
    t0 = time.monotonic()
    while any(_alive(w) for w in workers) and time.monotonic() - t0 < 10:
        time.sleep(0.1)
    assert not [w for w in workers if _alive(w)], "workers outlived their driver"


def test_second_ctrl_c_exits_at_once_and_damages_nothing(tmp_path, noise_cache):
    folder = tmp_path / "twice"
    proc = subprocess.Popen(_train_args(folder, 1, ["--checkpoint-every", "0.05"]), env=_env(noise_cache),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for(folder / "checkpoint.dga")
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)
    assert proc.returncode == 130
    dga.read(folder / "checkpoint.dga")  # intact
    r = subprocess.run(_resume_args(folder), env=_env(noise_cache), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "resuming generation" in r.stdout


def test_resume_messages_and_test_episodes(tmp_path, noise_cache):
    folder = tmp_path / "msgs"
    args = _train_args(folder)[3:] + ["--cache-dir", str(noise_cache)]
    args[args.index("--test-episodes") + 1] = "2"
    args[args.index("--generations") + 1] = "1"
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    (folder / "test.json").unlink()
    r = CliRunner().invoke(cli, ["resume", str(folder), "--generations", "2", "--workers", "1",
                                 "--cache-dir", str(noise_cache)])
    assert r.exit_code == 0, r.output
    assert "resuming generation 2: 0 of 14 episodes done" in r.output
    assert "best elite test score" in r.output and (folder / "test.json").exists()  # as `train` does
    r = CliRunner().invoke(cli, ["resume", str(folder), "--generations", "2", "--cache-dir", str(noise_cache)])
    assert r.exit_code == 0 and "nothing to do" in r.output, r.output
