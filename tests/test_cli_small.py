"""The small things a new user met (issue 22, point 7): each one line in the CLI, each pinned here."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.cli.render import elite_basis
from deepga_cli.engine.config import TrainConfig
from deepga_cli.genome import dga
from helpers import assert_one_error_line

VECTORS = Path(__file__).resolve().parents[1] / "formats" / "vectors"


def _invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_deepga_alone_prints_the_help_not_an_error():
    for args in ((), ("noise",)):
        r = _invoke(*args)
        assert r.exit_code == 0 and r.stdout.startswith("Usage: ") and "error" not in r.output


def test_one_is_singular(tmp_path, noise_cache):
    gf = dga.read_genome(VECTORS / "genome-mlp-init.dga")
    one = tmp_path / "one.dga"
    dga.write(one, dataclasses.replace(gf, genome=gf.genome.child(1000, 0.01)))
    r = _invoke("decode", one, "-o", tmp_path / "w.h5", "--cache-dir", noise_cache)
    assert r.exit_code == 0 and "(1 mutation," in r.output
    r = _invoke("info", one)
    assert "1 mutation (" in r.output and "1 mutations" not in r.output


def test_train_help_shows_the_paper_values_and_the_presets_that_change_them():
    text = _invoke("train", "--help").output.replace("\n", " ")
    text = " ".join(text.split())
    assert "[paper: 1,000; hard-maze 100," in text and "quickstart 24]" in text  # --population
    assert "[paper: 0.002;" in text and "Where the forward passes run" in text  # --sigma, --device
    assert "Seed of the table's generator" in _invoke("noise", "build", "--help").output


def test_noise_verify_json_and_the_build_command_it_suggests(tmp_path, noise_cache):
    r = _invoke("noise", "verify", "--length", 1 << 22, "--cache-dir", noise_cache, "--json")
    doc = json.loads(r.stdout)
    assert r.exit_code == 0 and doc["ok"] is True and doc["length"] == 1 << 22 and len(doc["sha256"]) == 64
    r = _invoke("noise", "verify", "--length", 1234, "--cache-dir", tmp_path)
    assert_one_error_line(r, f"deepga noise build --length 1234 --cache-dir {tmp_path}`")


def test_the_elite_summary_says_what_its_score_is():
    assert elite_basis(TrainConfig()) == "mean of its re-evaluation episodes"
    assert elite_basis(TrainConfig(elite_episodes=0, elite_candidates=1)) == "its training episode's score"
    assert elite_basis(TrainConfig(elite_episodes=0, episodes=5)) == "mean of its training episodes"


def test_a_small_population_lowers_the_presets_elite_candidates(tmp_path, noise_cache):
    r = _invoke("train", "--preset", "quickstart", "--env", "HardMaze", "--arch", "mlp-small", "--population", 2,
                "--truncation", 2, "--generations", 1, "--noise-length", 1 << 22, "--max-episode-frames", 400,
                "--workers", 1, "--test-episodes", 0, "-o", tmp_path / "r", "--cache-dir", noise_cache)
    assert r.exit_code == 0, r.output
    assert "mean of its re-evaluation episodes" in r.output  # quickstart re-evaluates (3 episodes)
    assert json.loads((tmp_path / "r" / "config.json").read_text())["config"]["elite_candidates"] == 2
    r = _invoke("train", "--preset", "quickstart", "--population", 2, "--truncation", 2, "--elite-candidates", 3,
                "--dry-run")
    assert_one_error_line(r, "--elite-candidates")  # given by hand, it is checked, never corrected


def test_eval_of_an_npz_export_says_what_to_do(tmp_path, noise_cache):
    out = tmp_path / "w.npz"
    assert _invoke("decode", VECTORS / "genome-mlp-init.dga", "-o", out, "--cache-dir", noise_cache).exit_code == 0
    assert_one_error_line(_invoke("eval", out), "not a .npz export", "deepga decode", "w.h5")


def test_one_generation_and_one_worker_are_singular(tmp_path, noise_cache):
    base = ["--preset", "hard-maze", "--generations", "1", "--population", "4", "--truncation", "2", "--workers", "1",
            "--slots", "1", "--cache-dir", noise_cache]
    r = _invoke("train", *base, "--out", tmp_path / "run")
    assert r.exit_code == 0 and "done: 1 generation," in r.output, r.output
    r = _invoke("train", *base, "--out", tmp_path / "dry", "--dry-run")
    assert r.exit_code == 0 and "with 1 worker x 1 slot" in r.output and "(s)" not in r.output, r.output


def test_info_of_an_empty_population_claims_no_compression():
    r = _invoke("info", VECTORS / "population-empty.dga")
    assert r.exit_code == 0 and "0 members" in r.output and "compression" not in r.output, r.output
