"""Training end to end on a real Atari game with tiny budgets: determinism, resume, kills, errors."""

from __future__ import annotations

import errno
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.engine import run as run_mod
from deepga_cli.engine.config import RunOptions, TrainConfig
from deepga_cli.errors import CheckpointWriteError, ConfigError, RunFolderError, UnknownNameError
from deepga_cli.genome import dga
from helpers import files, timing_free

TINY = TrainConfig(
    env="Frostbite", arch="nature-dqn", population=6, truncation=3, sigma=0.01, elite_candidates=3,
    elite_episodes=2, frames=10**9, generations=4, max_episode_frames=240, noise_length=1 << 22, seed=7,
)
REPO = Path(__file__).resolve().parents[1]






def train(folder, config=TINY, workers=1, cache_dir=None, **kw):
    run = run_mod.start(folder, config, RunOptions(workers=workers, slots=4), cache_dir=cache_dir, **kw)
    return list(run_mod.train(run))


@pytest.fixture(scope="module")
def straight(tmp_path_factory, noise_cache):
    folder = tmp_path_factory.mktemp("straight") / "run"
    records = train(folder, cache_dir=noise_cache)
    return folder, records


def test_run_folder_contents(straight):
    folder, records = straight
    assert [r["generation"] for r in records] == [1, 2, 3, 4]
    cfg = json.loads((folder / "config.json").read_text())
    assert TrainConfig.from_json(cfg["config"]) == TINY.replace(profile="deepga-v1")  # recorded resolved
    log = timing_free(folder)
    assert len(log) == 4
    for r in records:
        assert r["frames"] > 0 and r["generation_frames"] > 0
        assert len(r["candidate_scores"]) == 3  # gen 1: top 3; later: top 2 + previous elite
    assert records[-1]["frames"] == sum(r["generation_frames"] for r in records)
    elite = dga.read_genome(folder / "elite.dga")
    assert elite.genome.digest() == records[-1]["elite_sha256"]
    assert len(elite.genome) <= 4 and elite.meta["generation"] == 4
    best = dga.read_genome(folder / "best.dga")
    assert best.meta["fitness"] == max(r["elite_score"] for r in records)
    pop = dga.read(folder / "checkpoint.dga")
    assert isinstance(pop, dga.PopulationFile) and pop.state["strategy"]["generation"] == 4


def test_frames_are_game_frames_and_capped(straight):
    _, records = straight
    # 6 training episodes + 3 candidates x 2 episodes, each at most 240 game frames after its
    # reset plus up to 29 reset no-op frames (the frames the emulator emitted).
    for r in records:
        assert 12 * 4 <= r["generation_frames"] <= 12 * (240 + 29)


def test_one_and_two_workers_identical(straight, tmp_path, noise_cache):
    folder, _ = straight
    other = tmp_path / "two"
    train(other, workers=2, cache_dir=noise_cache)
    assert timing_free(other) == timing_free(folder)
    assert files(other) == files(folder)


def test_resume_equals_straight(straight, tmp_path, noise_cache):
    folder, _ = straight
    part = tmp_path / "part"
    train(part, TINY.replace(generations=2), cache_dir=noise_cache)
    assert len(timing_free(part)) == 2
    run = run_mod.resume(part, generations=4, options=RunOptions(workers=1, slots=4), cache_dir=noise_cache)
    list(run_mod.train(run))
    assert timing_free(part) == timing_free(folder)
    assert files(part) == files(folder)


@pytest.mark.parametrize("older", [1, 2])
def test_resume_refuses_a_run_whose_results_an_older_deepga_computed(tmp_path, noise_cache, older):
    """A run id names what a run computes; a run of older results (1: before the matrix-vector kernel, 2: before
    the nonzero sums) is refused in one line naming what changed since, not continued with other numerics."""
    part = tmp_path / "old"
    train(part, TINY.replace(generations=1), cache_dir=noise_cache)
    doc = json.loads((part / "config.json").read_text())
    config = TrainConfig.from_json(doc["config"])
    assert run_mod.RESULTS == 3
    assert doc["run_id"] == run_mod.run_id(config) != run_mod.run_id(config, results=older)
    (part / "config.json").write_text(json.dumps({**doc, "run_id": run_mod.run_id(config, results=older)}))
    changes = "matrix-vector kernel; .*" if older == 1 else ""
    with pytest.raises(RunFolderError, match=rf"whose results differ from this one.s \(results {older}, this deepga"
                                             rf" computes results 3; CHANGELOG: .*{changes}non-zero inputs. weight rows"
                                             r".* cannot be continued exactly"):
        run_mod.resume(part, generations=2, options=RunOptions(workers=1, slots=4), cache_dir=noise_cache)


def test_resume_when_done_does_nothing(straight, noise_cache):
    folder, _ = straight
    before = files(folder)
    run = run_mod.resume(folder, options=RunOptions(workers=1, slots=4), cache_dir=noise_cache)
    assert list(run_mod.train(run)) == []
    assert files(folder) == before


def _cli_train(folder, cache, extra=()):
    args = [sys.executable, "-m", "deepga_cli", "train", "--env", "Frostbite", "--arch", "nature-dqn",
            "--population", "6", "--truncation", "3", "--sigma", "0.01", "--elite-candidates", "3",
            "--elite-episodes", "2", "--generations", "4", "--max-episode-frames", "240",
            "--noise-length", str(1 << 22), "--seed", "7", "--workers", "1", "--slots", "4", "--quiet",
            "--out", str(folder), *extra]
    return args


def test_sigkill_at_random_moments_resumes_to_same_result(straight, tmp_path, noise_cache):
    """Kill a CLI run with SIGKILL several times (mid-generation, mid-checkpoint, in generation 1 too); resumes
    with a checkpoint of the finished episodes every 0.3 s end where a clean run ends."""
    folder, _ = straight
    killed = tmp_path / "killed"
    env = dict(os.environ, DEEPGA_CACHE_DIR=str(noise_cache), PYTHONPATH=str(REPO))
    rng = random.Random(1)
    every = ["--checkpoint-every", "0.3"]
    start = time.monotonic()  # an uninterrupted run first: the kills fall within its length on any machine
    subprocess.run(_cli_train(tmp_path / "whole", noise_cache, every), env=env, check=True, capture_output=True)
    length = time.monotonic() - start
    proc = subprocess.Popen(_cli_train(killed, noise_cache, every), env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    kills = 0
    for _ in range(12):
        time.sleep(rng.uniform(0.15, 0.5) * length)  # 1.5-5 s on the 2-core Xeon, where the run takes ~10 s
        if proc.poll() is not None:
            break
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kills += 1
        resume = [sys.executable, "-m", "deepga_cli", "resume", str(killed), "--quiet", "--workers", "1", "--slots", "4",
                  *every]
        cmd = resume if (killed / "config.json").exists() else _cli_train(killed, noise_cache, ["--force", *every])
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert proc.wait(timeout=300) == 0, proc.stderr.read().decode()
    assert kills >= 2
    assert timing_free(killed) == timing_free(folder) == timing_free(tmp_path / "whole")
    assert files(killed) == files(folder)


def test_full_disk_fails_clearly_and_keeps_checkpoint(tmp_path, noise_cache, monkeypatch):
    folder = tmp_path / "full"
    run = run_mod.start(folder, TINY, RunOptions(workers=1, slots=4), cache_dir=noise_cache)
    gen = run_mod.train(run)
    next(gen)
    before = files(folder)
    import deepga_cli.genome.atomic as atomic

    real = atomic.os.fdopen

    class Full:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *a):
            self.f.close()

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device", str(folder))

    monkeypatch.setattr(atomic.os, "fdopen", lambda fd, mode: Full(real(fd, mode)))
    with pytest.raises(CheckpointWriteError, match="no space|No space"):
        next(gen)
    monkeypatch.undo()
    gen.close()
    assert files(folder) == before
    assert not [p for p in folder.iterdir() if p.name.endswith(".tmp")]
    assert len(timing_free(folder)) == 1


@pytest.mark.parametrize(
    "change, pattern",
    [
        (dict(truncation=7), "--truncation"),
        (dict(sigma=0.0), "--sigma"),
        (dict(sigma=-1.0), "--sigma"),
        (dict(frames=0), "--frames"),
        (dict(elite_candidates=9), "--elite-candidates"),
    ],
)
def test_impossible_hyperparameters(change, pattern):
    with pytest.raises(ConfigError, match=pattern):
        TINY.replace(**change)


def test_unknown_env_suggests(tmp_path, noise_cache):
    with pytest.raises(UnknownNameError, match="Frostbite"):
        run_mod.start(tmp_path / "x", TINY.replace(env="Frostbyte"), cache_dir=noise_cache)


def test_existing_folder_needs_force(straight, noise_cache):
    folder, _ = straight
    with pytest.raises(RunFolderError, match="resume"):
        run_mod.start(folder, TINY, cache_dir=noise_cache)


@pytest.mark.parametrize(
    "args, text",
    [
        (["--truncation", "50", "--population", "10"], "--truncation"),
        (["--sigma", "-0.1"], "--sigma"),
        (["--frames", "0"], "frames"),
        (["--env", "Frostbyte"], "did you mean"),
    ],
)
def test_cli_errors_are_one_line(args, text, tmp_path, noise_cache):
    result = CliRunner().invoke(cli, ["train", "--out", str(tmp_path / "r"), "--cache-dir", str(noise_cache), *args])
    assert result.exit_code != 0
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and text.lower() in lines[0].lower(), result.output
    assert "Traceback" not in result.output


def test_cli_train_then_resume(tmp_path, noise_cache):
    folder = tmp_path / "cli"
    r = CliRunner().invoke(cli, _cli_train(folder, noise_cache)[3:] + ["--cache-dir", str(noise_cache)])
    assert r.exit_code == 0, r.output
    assert "best elite" in r.output
    r = CliRunner().invoke(cli, ["train", "--out", str(folder), "--cache-dir", str(noise_cache)])
    assert r.exit_code != 0 and "resume" in r.output
    r = CliRunner().invoke(cli, ["resume", str(folder), "--generations", "5", "--cache-dir", str(noise_cache)])
    assert r.exit_code == 0, r.output
    assert "gen     5" in r.output


def test_eval_is_deterministic_across_workers(straight, noise_cache):
    folder, _ = straight
    runs = []
    for workers in ("1", "2"):
        r = CliRunner().invoke(cli, ["eval", str(folder / "best.dga"), "--episodes", "4", "--max-frames", "240",
                                     "--workers", workers, "--slots", "2", "--json", "--cache-dir", str(noise_cache)])
        assert r.exit_code == 0, r.output
        runs.append(json.loads(r.output))
    assert runs[0] == runs[1]
    s = runs[0]
    assert s["episodes"] == 4 and len(s["scores"]) == 4 and s["frames"] == sum(s["episode_frames"])
    assert s["ci95_median"][0] <= s["median"] <= s["ci95_median"][1]
    assert s["mean"] == pytest.approx(sum(s["scores"]) / 4)


def test_envs_lists_the_paper_games():
    r = CliRunner().invoke(cli, ["envs"])
    assert r.exit_code == 0 and "Frostbite" in r.output and "Zaxxon" in r.output


def test_live_display_renders_progress(straight, noise_cache):
    """On a terminal the run shows a progress bar with frames against the budget; elsewhere plain lines."""
    import io

    from rich.console import Console

    from deepga_cli.cli.render import TrainDisplay

    folder, records = straight
    run = run_mod.resume(folder, generations=4, cache_dir=noise_cache)
    for terminal, expect in ((True, "frames"), (False, "gen     4")):
        buf = io.StringIO()
        con = Console(file=buf, force_terminal=terminal, width=160)
        with TrainDisplay(con, run) as display:
            for r in records:
                display.update(r)
        display.summary()
        text = buf.getvalue()
        assert expect in text and "best elite" in text
        assert ("\\x1b[" in repr(text)) == terminal  # colours and cursor moves only on a terminal
