"""GA-NS and the GA on the Hard Maze end to end: the CLI, exact resume with the archive, eval, decode, plot-maze."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.engine import run as run_mod
from deepga_cli.engine.config import RunOptions, TrainConfig
from deepga_cli.genome import dga
from helpers import timing_free

NS = TrainConfig(env="HardMaze", algo="ns", arch="mlp-small", population=20, truncation=4, sigma=0.05,
                 elite_candidates=1, elite_episodes=0, frames=10**9, generations=6, max_episode_frames=400,
                 noise_length=1 << 22, archive_p=0.2, novelty_k=5, seed=3)


def train(folder, config, workers=1, cache_dir=None):
    return list(run_mod.train(run_mod.start(folder, config, RunOptions(workers=workers, slots=8), cache_dir=cache_dir)))




@pytest.fixture(scope="module")
def straight(tmp_path_factory, noise_cache):
    folder = tmp_path_factory.mktemp("ns") / "run"
    return folder, train(folder, NS, cache_dir=noise_cache)


def test_ns_run_logs_novelty_and_keeps_its_archive(straight):
    folder, records = straight
    assert [r["generation"] for r in records] == list(range(1, 7))
    sizes = [r["archive_size"] for r in records]
    assert sizes == sorted(sizes) and sizes[-1] > 0
    assert all(r["generation_frames"] == (20 + (r["generation"] > 1)) * 400 for r in records)  # +1: the elite replayed
    pop = dga.read(folder / "checkpoint.dga")
    assert pop.arrays["archive"].shape == (sizes[-1], 2)
    last = np.load(folder / "behaviors" / "g000006.npz", allow_pickle=False)
    assert last["population"].shape == (20, 2) and np.isfinite(last["novelty"]).all()
    np.testing.assert_array_equal(last["archive"], pop.arrays["archive"].astype(np.float32))
    scores = [r["best_score"] for r in records]
    assert scores == sorted(scores)  # the best elite can only improve in a deterministic maze


def test_ns_resume_is_exact_with_the_archive(straight, tmp_path, noise_cache):
    folder, _ = straight
    part = tmp_path / "part"
    train(part, NS.replace(generations=3), cache_dir=noise_cache)
    run = run_mod.resume(part, generations=6, options=RunOptions(workers=2, slots=8), cache_dir=noise_cache)
    list(run_mod.train(run))
    assert timing_free(part) == timing_free(folder)
    for f in ("elite.dga", "best.dga"):
        assert (part / f).read_bytes() == (folder / f).read_bytes()
    for g in range(1, 7):
        a, b = (np.load(x / "behaviors" / f"g{g:06d}.npz") for x in (folder, part))
        assert all(np.array_equal(a[k], b[k], equal_nan=True) for k in a.files)


def test_cli_train_ns_then_eval_decode_and_plot_maze(tmp_path, noise_cache):
    out = tmp_path / "cli"
    runner = CliRunner()
    args = ["train", "--env", "HardMaze", "--algo", "ns", "--arch", "mlp-small", "--population", "12", "--truncation",
            "3", "--elite-episodes", "0", "--sigma", "0.05", "--generations", "2", "--noise-length", str(1 << 22),
            "--workers", "1", "--quiet", "--cache-dir", str(noise_cache), "--out", str(out), "--test-episodes", "2"]
    r = runner.invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert json.loads((out / "test.json").read_text())["episodes"] == 2
    best = json.loads((out / "log.jsonl").read_text().splitlines()[-1])["best_score"]
    r = runner.invoke(cli, ["eval", str(out / "best.dga"), "--episodes", "2", "--json", "--workers", "1",
                            "--cache-dir", str(noise_cache)])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.output[r.output.index("{"):])
    # deterministic: what the training's test episodes measured (2 episodes: the matrix kernel), and, to the
    # last bits of the other dense kernel, what its population episode measured (1 episode: matrix-vector)
    assert summary["scores"] == json.loads((out / "test.json").read_text())["scores"]
    assert summary["scores"] == pytest.approx([best, best], rel=1e-6)
    r = runner.invoke(cli, ["eval", str(out / "best.dga"), "--episodes", "1", "--json", "--workers", "1",
                            "--cache-dir", str(noise_cache)])
    assert json.loads(r.output[r.output.index("{"):])["scores"] == [best]  # exactly, with the kernel of 1 episode
    r = runner.invoke(cli, ["decode", str(out / "best.dga"), "-o", str(tmp_path / "net.h5"), "--cache-dir", str(noise_cache)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli, ["eval", str(tmp_path / "net.h5"), "--episodes", "1", "--json", "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output[r.output.index("{"):])["scores"] == [best]
    r = runner.invoke(cli, ["plot-maze", str(out), "-o", str(tmp_path / "maze.png")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "maze.png").stat().st_size > 10_000


def test_ns_on_atari_is_one_clear_line(tmp_path, noise_cache):
    r = CliRunner().invoke(cli, ["train", "--env", "Pong", "--algo", "ns", "--arch", "nature-dqn", "--noise-length",
                                 str(1 << 22), "--cache-dir", str(noise_cache), "--out", str(tmp_path / "x")])
    assert r.exit_code == 2
    assert r.output.strip().splitlines() == [r.output.strip()] and "behaviour characteristic" in r.output


def test_derived_seed_run_resumes_exactly_and_writes_small_genomes(tmp_path, noise_cache):
    ga = NS.replace(algo="ga", seed_mode="derived", generations=4)
    whole, part = tmp_path / "whole", tmp_path / "part"
    train(whole, ga, cache_dir=noise_cache)
    train(part, ga.replace(generations=2), cache_dir=noise_cache)
    list(run_mod.train(run_mod.resume(part, generations=4, options=RunOptions(workers=1, slots=8),
                                      cache_dir=noise_cache)))
    assert timing_free(part) == timing_free(whole)
    for f in ("elite.dga", "best.dga"):
        assert (part / f).read_bytes() == (whole / f).read_bytes()
    pop = dga.read(whole / "checkpoint.dga")
    assert all(g.children is not None for g in pop.genomes)
    elite = dga.read_genome(whole / "elite.dga").genome
    assert elite.children is not None and len(elite.children) == len(elite)


def test_image_maze_small_preset_trains_a_generation_end_to_end(tmp_path, noise_cache):
    """`--preset image-hard-maze-small` (conv-tiny on 84x84x4 images, GA-NS): two tiny generations, a test episode."""
    out = tmp_path / "img"
    args = ["train", "--preset", "image-hard-maze-small", "--population", "4", "--truncation", "2", "--generations", "2",
            "--max-episode-frames", "12", "--noise-length", str(1 << 22), "--workers", "1", "--slots", "3", "--quiet",
            "--cache-dir", str(noise_cache), "--out", str(out)]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    config = json.loads((out / "config.json").read_text())
    assert (config["config"]["arch"], config["env"]["id"]) == ("conv-tiny", "deepga/ImageHardMaze-v0")
    assert config["n_params"] == 27_754
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [r["generation_frames"] for r in log] == [4 * 12, 5 * 12]  # the elite replayed as the fifth
    assert all(len(r["elite_behavior"]) == 2 for r in log)
    assert json.loads((out / "test.json").read_text())["episodes"] == 1  # the preset's one test episode


def test_paper_image_maze_preset_trains_a_tiny_generation(tmp_path, noise_cache):
    """`--preset image-hard-maze` (atari-large, whose default head is argmax) gets the maze's two continuous outputs."""
    out = tmp_path / "paper"
    args = ["train", "--preset", "image-hard-maze", "--population", "2", "--truncation", "1", "--generations", "1",
            "--max-episode-frames", "4", "--noise-length", str(1 << 22), "--workers", "1", "--quiet",
            "--cache-dir", str(noise_cache), "--out", str(out)]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert json.loads((out / "config.json").read_text())["arch"]["output"] == "continuous"
