"""The Python API (deepga_cli.api): the same runs as the CLI, a callback that can stop a run, ask/tell, the example."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from click.testing import CliRunner

import deepga_cli.api as dg
from deepga_cli.cli.main import cli
from helpers import files, timing_free

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(population=8, truncation=3, generations=3, noise_length=1 << 22)


def test_train_from_python_writes_the_run_the_cli_writes(tmp_path, noise_cache):
    config = dg.preset("hard-maze", **TINY)
    seen = []
    run = dg.train(config, tmp_path / "py", on_generation=seen.append, cache_dir=noise_cache)
    assert [r["generation"] for r in seen] == [1, 2, 3] and run.strategy.generation == 3
    r = CliRunner().invoke(cli, ["train", "--preset", "hard-maze", "--population", "8", "--truncation", "3",
                                 "--generations", "3", "--noise-length", str(1 << 22), "--workers", "1",
                                 "--test-episodes", "0", "-o", str(tmp_path / "cli"), "--cache-dir", str(noise_cache)])
    assert r.exit_code == 0, r.output
    assert timing_free(tmp_path / "py") == timing_free(tmp_path / "cli")
    assert files(tmp_path / "py") == files(tmp_path / "cli")


def test_a_callback_stops_the_run_and_resume_reaches_the_same_result(tmp_path, noise_cache):
    config = dg.preset("hard-maze", **TINY)
    dg.train(config, tmp_path / "whole", cache_dir=noise_cache)
    run = dg.train(config, tmp_path / "split", on_generation=lambda r: r["generation"] < 1, cache_dir=noise_cache)
    assert run.strategy.generation == 1
    dg.resume(tmp_path / "split", cache_dir=noise_cache)
    assert timing_free(tmp_path / "split") == timing_free(tmp_path / "whole")
    assert files(tmp_path / "split") == files(tmp_path / "whole")


def test_load_inspect_decode_export_evaluate(tmp_path, noise_cache):
    run = dg.train(dg.preset("hard-maze", **TINY), tmp_path / "r", cache_dir=noise_cache)
    best = tmp_path / "r" / "best.dga"
    gf = dg.load_genome(best)
    assert dg.inspect(best)["genome_sha256"] == gf.genome.digest()
    table = dg.noise_table(gf, cache_dir=noise_cache)
    theta = dg.decode(gf, table)
    assert np.array_equal(theta, dg.decode(gf.genome, table, arch=gf.arch))
    attrs = dg.export(best, tmp_path / "best.h5", table=table)
    scores = dg.evaluate(best, episodes=1, table=table)
    assert scores.summary()["mean"] == dg.evaluate(tmp_path / "best.h5", episodes=1).summary()["mean"]
    assert scores.summary()["mean"] == run.strategy.best_score  # the maze is deterministic
    assert attrs["params_sha256"] == dg.export(gf, tmp_path / "best.pt", table=table)["params_sha256"]
    obs = np.zeros((1, *gf.arch.input_shape), np.float32)
    import torch

    with torch.no_grad():
        out = dg.PolicyNet.from_state_dict(torch.load(tmp_path / "best.pt", weights_only=True))(torch.as_tensor(obs))
    assert out.shape == (1, gf.arch.n_outputs)


def test_ask_tell_in_ones_own_loop_with_deepga_evaluator(noise_cache):
    config = dg.preset("hard-maze", **TINY)
    arch = dg.network(config)
    table = dg.noise_table(length=config.noise_length, cache_dir=noise_cache)
    s = dg.strategy(config, arch.n_params, len(table))
    records = []
    with dg.evaluator(config, table, arch) as ev:
        while s.generation < 2:
            record = s.tell(ev.evaluate(s.ask(), s.parents))
            if record is not None:
                records.append(record)
    assert [r["generation"] for r in records] == [1, 2] and s.elite is not None


def test_the_example_script_runs(tmp_path, noise_cache):
    env = dict(os.environ, PYTHONPATH=str(ROOT), DEEPGA_CACHE_DIR=str(noise_cache))
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "python_api.py"), "--generations", "2",
                          "--out", str(tmp_path / "run")], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "own loop: generation 3" in out.stdout and (tmp_path / "run" / "best.pt").is_file()
    assert (tmp_path / "run" / "log.csv").read_text().count("\n") == 3  # header and two generations


def test_mistakes_are_config_errors_that_leave_no_run_folder(tmp_path, noise_cache):
    import pytest

    with pytest.raises(dg.DeepgaError, match=r"unknown config field\(s\) \['populaton'\]"):
        dg.preset("hard-maze", populaton=8)  # a TypeError from the dataclass before
    config = dg.preset("hard-maze", **TINY)
    with pytest.raises(dg.DeepgaError, match="'tensorbord' is not a logger"):
        dg.train(config, tmp_path / "r", log=["csv", "tensorbord"], cache_dir=noise_cache)
    assert not (tmp_path / "r").exists()  # so the corrected call needs no force=True
    dg.train(config.replace(generations=1), tmp_path / "r", log="csv", cache_dir=noise_cache)  # one sink as a string
    assert (tmp_path / "r" / "log.csv").read_text().count("\n") == 2


def test_a_failed_start_leaves_no_run_folder_and_the_retry_needs_no_force(tmp_path, noise_cache, monkeypatch):
    import pytest

    from deepga_cli.engine import run as run_mod
    from deepga_cli.errors import ClusterError

    def no_cluster(*a, **k):
        raise ClusterError("--ray auto: Ray is not installed; pip install 'deepga[ray]'")

    config = dg.preset("hard-maze", **TINY).replace(generations=1)
    monkeypatch.setattr(run_mod, "make_evaluator", no_cluster)
    with pytest.raises(ClusterError):
        dg.train(config, tmp_path / "r", cache_dir=noise_cache)
    assert not (tmp_path / "r").exists()  # config.json was written before the evaluator failed, and removed
    monkeypatch.undo()
    run = dg.train(config, tmp_path / "r", cache_dir=noise_cache)
    assert run.strategy.generation == 1 and (tmp_path / "r" / "checkpoint.dga").is_file()
