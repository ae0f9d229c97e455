"""`deepga train --config FILE`, `--dry-run`, `-o/--output/--out`, and a failed start that leaves nothing behind."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.errors import ClusterError
from helpers import assert_one_error_line, timing_free

TINY = ["--preset", "hard-maze", "--population", "8", "--truncation", "3", "--noise-length", str(1 << 22),
        "--workers", "1", "--test-episodes", "0", "--generations", "2"]


def _invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.mark.parametrize("flag", ["-o", "--output", "--out"])
def test_output_spellings(tmp_path, noise_cache, flag):
    r = _invoke("train", *TINY, flag, tmp_path / "r", "--cache-dir", noise_cache)
    assert r.exit_code == 0, r.output
    assert (tmp_path / "r" / "best.dga").is_file()


def test_config_file_repeats_a_run_and_options_override_it(tmp_path, noise_cache):
    assert _invoke("train", *TINY, "--seed", 5, "-o", tmp_path / "a", "--cache-dir", noise_cache).exit_code == 0
    config = tmp_path / "a" / "config.json"
    r = _invoke("train", "--config", config, "--workers", 1, "--test-episodes", 0, "-o", tmp_path / "b",
                "--cache-dir", noise_cache)
    assert r.exit_code == 0, r.output
    assert timing_free(tmp_path / "a") == timing_free(tmp_path / "b")
    r = _invoke("train", "--config", config, "--seed", 6, "--generations", 1, "--workers", 1, "--test-episodes", 0,
                "-o", tmp_path / "c", "--cache-dir", noise_cache)
    assert r.exit_code == 0, r.output
    c = json.loads((tmp_path / "c" / "config.json").read_text())["config"]
    a = json.loads(config.read_text())["config"]
    assert c == dict(a, seed=6, generations=1)


def test_config_file_of_fields_applies_over_the_preset(tmp_path, noise_cache):
    fields = tmp_path / "fields.json"
    fields.write_text(json.dumps({"population": 6, "truncation": 2, "sigma_schedule": [[2, 0.01]]}))
    r = _invoke("train", "--preset", "hard-maze", "--config", fields, "--noise-length", 1 << 22, "--generations", 1,
                "--workers", 1, "--test-episodes", 0, "-o", tmp_path / "r", "--cache-dir", noise_cache)
    assert r.exit_code == 0, r.output
    c = json.loads((tmp_path / "r" / "config.json").read_text())["config"]
    assert (c["population"], c["truncation"], c["sigma_schedule"], c["env"]) == (6, 2, [[2, 0.01]], "HardMaze")


def test_config_file_with_an_unknown_key_is_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"populaton": 6}))
    assert_one_error_line(_invoke("train", "--config", bad, "-o", tmp_path / "r"), "populaton", "unknown")


def test_dry_run_prints_config_and_estimate_and_writes_nothing(tmp_path, noise_cache):
    r = _invoke("train", *TINY, "--dry-run", "-o", tmp_path / "r", "--cache-dir", noise_cache)
    assert r.exit_code == 0, r.output
    assert '"population": 8' in r.output and "frames/s" in r.output and "budget" in r.output
    assert "about" in r.output and not (tmp_path / "r").exists()


def test_a_failed_start_leaves_no_folder_and_the_retry_needs_no_force(tmp_path, noise_cache, monkeypatch):
    from deepga_cli.engine import run as run_mod

    def no_cluster(*a, **k):
        raise ClusterError("--ray auto: Ray is not installed; pip install 'deepga[ray]'")

    monkeypatch.setattr(run_mod, "make_evaluator", no_cluster)
    r = _invoke("train", *TINY, "-o", tmp_path / "r", "--cache-dir", noise_cache)
    assert_one_error_line(r, "Ray")
    assert not (tmp_path / "r").exists()
    monkeypatch.undo()
    r = _invoke("train", *TINY, "-o", tmp_path / "r", "--cache-dir", noise_cache)
    assert r.exit_code == 0, r.output


def test_a_refused_start_leaves_the_existing_run_alone(tmp_path, noise_cache):
    folder = tmp_path / "r"
    folder.mkdir()
    (folder / "config.json").write_text("{}")
    (folder / "log.jsonl").write_text("")
    assert_one_error_line(_invoke("train", *TINY, "-o", folder, "--cache-dir", noise_cache), "--force")
    assert (folder / "config.json").read_text() == "{}" and (folder / "log.jsonl").exists()
