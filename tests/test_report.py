"""`deepga plot`, `report` and `plot-maze` on run folders written by hand (real training is too slow here)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.stats import ranksums

from deepga_cli.cli.main import DeepgaGroup
from deepga_cli.cli.report_cmds import COMMANDS
from deepga_cli.errors import RunFolderError
from deepga_cli.reporting import curves, maze_plot, maze_progress, tables
from deepga_cli.reporting.runs import final_score, load_run, load_runs
from helpers import assert_one_error_line

# A group of only these commands, with the real group's error handling (the lead registers them in main.py).
cli = DeepgaGroup("deepga")
for _c in COMMANDS:
    cli.add_command(_c)


def make_run(root: Path, name: str, env_id="ALE/Frostbite", algo="ga", seed=0, elite_scores=(1.0, 2.0, 3.0),
             frames_per_generation=10_000, eval_mean=None, test_mean=None, best_score=None) -> Path:
    """A run folder as `deepga train` writes it, with the fields reports read."""
    folder = root / name
    folder.mkdir(parents=True)
    config = {"env": env_id.split("/")[-1], "algo": algo, "seed": seed, "population": 4, "frames": 10**6}
    (folder / "config.json").write_text(json.dumps({"config": config, "env": {"id": env_id, "profile": "deepga-v1"}}))
    records, best = [], -np.inf
    for g, s in enumerate(elite_scores, start=1):
        best = max(best, s)
        records.append({"generation": g, "generation_frames": frames_per_generation,
                        "frames": g * frames_per_generation + seed * 7,  # runs do not share frame counts
                        "train_best": s + 1, "train_median": s - 1, "train_mean": s - 1, "elite_score": s,
                        "best_score": best if best_score is None else best_score, "best_generation": g})
    (folder / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    for fname, mean in (("eval.json", eval_mean), ("test.json", test_mean)):
        if mean is not None:
            (folder / fname).write_text(json.dumps({"episodes": 200 if fname == "eval.json" else 8, "scores": [mean],
                                                    "mean": mean, "median": mean, "ci95_median": [mean, mean],
                                                    "frames": 1000, "genome": str(folder / "best.dga")}))
    return folder


def make_maze_run(root: Path, generations=3, n=30, archive=True) -> Path:
    folder = make_run(root, "maze-ns", env_id="deepga/HardMaze-v0", algo="ns", elite_scores=[-100.0] * generations)
    (folder / "behaviors").mkdir()
    rng = np.random.default_rng(0)
    for g in range(1, generations + 1):
        pop = np.column_stack([rng.uniform(10, 190, n), rng.uniform(10, 200, n)]).astype(np.float32)
        np.savez(folder / "behaviors" / f"g{g:06d}.npz", population=pop, fitness=-rng.uniform(0, 200, n),
                 novelty=rng.uniform(0, 50, n), parents=np.array([-1, 0, 3, 5], dtype=np.int64),
                 elite=pop[0], archive=pop[: g * int(archive)], generation=np.int64(g))
    return folder


@pytest.fixture
def invoke():
    runner = CliRunner()
    return lambda *args: runner.invoke(cli, [str(a) for a in args])


@pytest.fixture
def two_games(tmp_path):
    """Frostbite: GA scores 10, 20, 30 (eval.json, test.json, log), RS 1, 2, 3; Skiing: RS beats GA."""
    r = tmp_path / "runs"
    make_run(r, "fb-ga-0", seed=0, eval_mean=10.0)
    make_run(r, "fb-ga-1", seed=1, test_mean=20.0)
    make_run(r, "fb-ga-2", seed=2, elite_scores=(5.0, 30.0, 12.0))  # log best_score: 30
    for s, v in enumerate((1.0, 2.0, 3.0)):
        make_run(r, f"fb-rs-{s}", algo="rs", seed=s, eval_mean=v)
    for s, v in enumerate((-5000.0, -6000.0)):
        make_run(r, f"sk-ga-{s}", env_id="ALE/Skiing", seed=s, eval_mean=v)
    for s, v in enumerate((-4000.0, -3000.0, -3500.0)):
        make_run(r, f"sk-rs-{s}", env_id="ALE/Skiing", algo="rs", seed=s, eval_mean=v)
    return sorted(r.iterdir())


# --- curves ---------------------------------------------------------------------------


def test_step_values_hold_each_generation_until_the_next_and_the_last_to_the_end():
    frames, values = np.array([10.0, 20.0, 30.0]), np.array([1.0, 5.0, 2.0])
    got = curves.step_values(frames, values, np.array([0.0, 10.0, 15.0, 20.0, 29.9, 30.0, 31.0]))
    np.testing.assert_array_equal(got, [np.nan, 1.0, 1.0, 5.0, 5.0, 2.0, 2.0])


def test_median_band_is_scipys_bootstrap_of_the_median_over_covering_runs():
    from scipy.stats import bootstrap

    v = np.array([[1.0, 2.0, np.nan], [3.0, 4.0, 7.0], [5.0, 9.0, np.nan], [6.0, 0.0, np.nan]])
    med, lo, hi = curves.median_band(v, n_resamples=2000)
    np.testing.assert_array_equal(med, [4.0, 3.0, 7.0])
    ref = bootstrap((v[:, :2],), np.median, axis=0, vectorized=True, n_resamples=2000, method="percentile",
                    batch=1000, rng=np.random.default_rng(curves.BOOTSTRAP_SEED)).confidence_interval
    np.testing.assert_array_equal(lo[:2], ref.low)
    np.testing.assert_array_equal(hi[:2], ref.high)
    assert np.isnan(lo[2]) and np.isnan(hi[2])  # one run covers the last point: no band


def test_curves_figure_has_a_panel_per_game_and_a_line_per_algorithm(two_games):
    fig = curves.curves_figure(load_runs(two_games))
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in axes] == ["Frostbite", "Skiing"]
    for ax in axes:
        assert len(ax.lines) == 2 and all(len(line.get_xdata()) == curves.GRID_POINTS for line in ax.lines)
        assert ax.get_xlabel() == "game frames" and ax.get_ylabel() == "score"
        assert len(ax.collections) == 2  # the bands
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert labels[0].startswith("GA (") and labels[1] == "RS (3 runs)"
    ga, rs = axes[0].lines
    assert ga.get_color() != rs.get_color()
    # Frostbite GA: elites (1, 2, 3), (1, 2, 3), (5, 30, 12); the grid starts when all three have one.
    assert ga.get_xdata()[0] == 10_014 and ga.get_xdata()[-1] == 30_014
    assert ga.get_ydata()[0] == 1.0 and ga.get_ydata()[-1] == 3.0
    assert set(ga.get_ydata()) == {1.0, 2.0, 3.0}
    assert axes[0].xaxis.get_major_formatter().__class__.__name__ == "EngFormatter"


def test_plot_writes_png_and_svg(invoke, two_games, tmp_path):
    from PIL import Image

    out = tmp_path / "curves.png"
    r = invoke("plot", *two_games, "-o", out, "--svg", "--title", "two games")
    assert r.exit_code == 0, r.output
    assert "2 games, 2 groups, 11 runs" in r.output
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[0] > 300 and img.shape[1] > 600
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20  # lines, bands, text: not blank
    assert "<svg" in out.with_suffix(".svg").read_text()[:2000]
    r = invoke("plot", *two_games, "-o", tmp_path / "only.svg", "--metric", "train_best")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "only.svg").read_text().lstrip().startswith("<?xml")


# --- report ---------------------------------------------------------------------------


def test_final_score_prefers_eval_then_test_then_log(tmp_path):
    a = make_run(tmp_path, "a", eval_mean=7.0, test_mean=5.0)
    b = make_run(tmp_path, "b", test_mean=5.0)
    c = make_run(tmp_path, "c", elite_scores=(1.0, 4.0, 2.0))
    assert [(s.score, s.source) for s in map(final_score, map(load_run, (a, b, c)))] == [
        (7.0, "eval.json"), (5.0, "test.json"), (4.0, "log")]


def test_report_numbers_on_a_hand_made_case(two_games):
    rep = tables.build_report(load_runs(two_games))
    assert rep.games == ["ALE/Frostbite", "ALE/Skiing"] and rep.algos == ["ga", "rs"]
    assert rep.medians == {"ALE/Frostbite": {"ga": 20.0, "rs": 2.0}, "ALE/Skiing": {"ga": -5500.0, "rs": -3500.0}}
    assert rep.counts["ALE/Skiing"] == {"ga": 2, "rs": 3}
    assert rep.wins == {("ga", "rs"): 1, ("rs", "ga"): 1} and rep.compared[("ga", "rs")] == 2
    assert tables.head_to_head_matrix(rep) == [["GA", None, 1], ["RS", 1, None]]
    fb, sk = rep.ranksums
    assert (fb.algo_a, fb.algo_b, fb.n_a, fb.n_b) == ("ga", "rs", 3, 3)
    assert not fb.testable and not sk.testable and fb.p_value is None and sk.statistic is None  # < 5 runs a side
    sources = {s.run.folder.name: s.source for s in rep.scores}
    assert sources["fb-ga-0"] == "eval.json" and sources["fb-ga-1"] == "test.json" and sources["fb-ga-2"] == "log"


def parse_markdown_tables(text: str) -> list[list[list[str]]]:
    """Every GitHub table in `text` as rows of cells (header first), checking the separator row."""
    found, block = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            assert line.endswith("|"), line
            block.append([c.strip() for c in line[1:-1].split(" | ")])
        elif block:
            assert all(set(c) <= set("- ") for c in block[1]), block[1]
            assert all(len(r) == len(block[0]) for r in block), block
            found.append([block[0]] + block[2:])
            block = []
    return found


def test_report_markdown_is_github_tables(invoke, two_games):
    r = invoke("report", *two_games, "--markdown")
    assert r.exit_code == 0, r.output
    found = parse_markdown_tables(r.output)
    assert len(found) == 4  # per run, medians, head-to-head, rank-sum
    per_run, medians, h2h, tests = found
    assert per_run[0][:5] == ["game", "algorithm", "seed", "score", "source"] and len(per_run) == 12
    assert "log best_score" in {row[4] for row in per_run[1:]}
    assert medians[1] == ["Frostbite", "20.0 (n=3)", "2.0 (n=3)"]
    assert h2h[1] == ["GA", "", "1/2"]
    assert tests[1][1] == "GA vs RS" and tests[1][4] == "not testable (< 5 runs a side)"


def test_report_text_and_json(invoke, two_games):
    r = invoke("report", *two_games)
    assert r.exit_code == 0, r.output
    assert "Head-to-head" in r.output and "-5,500.0 (n=2)" in r.output
    r = invoke("report", *two_games, "--json")
    doc = json.loads(r.output)
    assert doc["medians"]["ALE/Skiing"]["rs"] == {"median": -3500.0, "runs": 3}
    assert {(h["algo"], h["other"], h["games_higher"]) for h in doc["head_to_head"]} == {("ga", "rs", 1), ("rs", "ga", 1)}
    assert len(doc["runs"]) == 11 and len(doc["ranksums"]) == 2


# --- plot-maze ------------------------------------------------------------------------


def test_maze_figure_draws_generation_elites_and_inverted_y(tmp_path):
    run = make_maze_run(tmp_path)
    fig, g = maze_plot.maze_figure(run, generation=2)
    ax = fig.axes[0]
    assert g == 2
    bottom, top = ax.get_ylim()
    assert bottom > top  # y grows downward in the maze file: start bottom left
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "population (30)" in labels and "selected parents (3)" in labels and "archive (2)" in labels
    elites = [line for line in ax.lines if len(line.get_xdata()) == 2]  # the elites of generations 1..2
    assert len(elites) == 1
    assert len(ax.collections[0].get_segments()) == len(maze_plot.geometry().walls)


def test_plot_maze_renders_a_png(invoke, tmp_path):
    from PIL import Image

    run = make_maze_run(tmp_path, archive=False)
    out = tmp_path / "maze.png"
    r = invoke("plot-maze", run, "-o", out)
    assert r.exit_code == 0, r.output
    assert "generation 3" in r.output
    img = np.asarray(Image.open(out).convert("RGB"))
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20


def test_exploration_counts_each_stretch_and_the_closest_end_along_the_way(tmp_path):
    # Offspring placed by hand in known stretches (tests/test_envs_maze.py pins the same points):
    # generation 1 at the start and the bottom right, 2 north of the middle corridor (skipping it), 3 in the
    # top corridor twice, back in Trap 2 and in the middle corridor.
    gens = {1: [(36, 184), (150, 190)], 2: [(100, 70)], 3: [(170, 15), (100, 20), (28, 59), (120, 130)]}
    folder = make_run(tmp_path, "maze-ns", env_id="deepga/HardMaze-v0", algo="ns", elite_scores=[-100.0] * 3)
    (folder / "behaviors").mkdir()
    for g, points in gens.items():
        pop = np.array(points, np.float32)
        n = len(pop)
        np.savez(folder / "behaviors" / f"g{g:06d}.npz", population=pop, fitness=np.zeros(n), novelty=np.zeros(n),
                 parents=np.array([0], dtype=np.int64), elite=pop[0], archive=np.zeros((0, 2), np.float32),
                 generation=np.int64(g))
    e = maze_progress.exploration(folder)
    assert e.generations == 3
    assert e.ends == (2, 1, 1, 1, 2, 0) and e.last == (1, 0, 1, 0, 2, 0)
    assert e.first == (1, 1, 2, 2, 3, None)  # the middle corridor counts as passed at generation 2
    assert e.furthest == 4 and e.past_middle == 3
    assert e.top_west_x == 100.0 and e.top_closest_xy == (100.0, 20.0) and e.top_closest == pytest.approx(69.0)


def test_exploration_of_a_run_without_behaviors_is_one_clear_error(tmp_path):
    folder = make_run(tmp_path, "atari")
    with pytest.raises(RunFolderError, match="has no behaviors"):
        maze_progress.exploration(folder)


# --- bad input: one line, no traceback ------------------------------------------------


def test_bad_inputs_give_one_line(invoke, tmp_path):
    good = make_run(tmp_path, "good")
    not_run = tmp_path / "not-a-run"
    not_run.mkdir()
    empty = make_run(tmp_path, "empty")
    (empty / "log.jsonl").write_text("")
    assert_one_error_line(invoke("plot", not_run, "-o", tmp_path / "c.png"), "not a run folder", "config.json")
    assert_one_error_line(invoke("plot", not_run, empty, "-o", tmp_path / "c.png"), "none of the 2 folders")
    assert_one_error_line(invoke("report", empty), "no generation yet")
    assert_one_error_line(invoke("plot", good, "-o", tmp_path / "c.pdf"), ".pdf", ".png or .svg")
    assert_one_error_line(invoke("plot", good, "-o", tmp_path / "no" / "such" / "c.png"), "cannot write")
    assert_one_error_line(invoke("plot", good, good, "-o", tmp_path / "c.png"), "given twice")
    assert_one_error_line(invoke("plot", good, "--metric", "nope"), "nope")
    assert_one_error_line(invoke("report", good, "--markdown", "--json"), "exclude each other")
    assert_one_error_line(invoke("plot-maze", good, "-o", tmp_path / "m.png"), "no behaviors")
    maze = make_maze_run(tmp_path)
    assert_one_error_line(invoke("plot-maze", maze, "--generation", 9, "-o", tmp_path / "m.png"), "1 to 3")
    (empty / "log.jsonl").write_text('{"generation": 1, "fra\n{"generation": 2, "frames": 3}\n')
    assert_one_error_line(invoke("report", empty), "damaged")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_unwritable_output_folder_is_one_line(invoke, tmp_path):
    good = make_run(tmp_path, "good")
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    assert_one_error_line(invoke("plot", good, "-o", locked / "c.png"), "cannot write")


def test_a_log_cut_short_while_writing_keeps_its_complete_records(tmp_path):
    run = make_run(tmp_path, "live")
    with open(run / "log.jsonl", "a") as f:
        f.write('{"generation": 4, "fra')
    assert len(load_run(run).log) == 3


def test_a_real_tiny_training_run_reports_and_plots(tmp_path, noise_cache, invoke):
    """End to end on what `deepga train` really writes: a 2-generation GA run and an RS run on Frostbite."""
    from deepga_cli.engine import run as run_mod
    from deepga_cli.engine.config import RunOptions, TrainConfig

    folders = []
    for algo in ("ga", "rs"):
        config = TrainConfig(env="Frostbite", algo=algo, arch="nature-dqn", population=4, truncation=2,
                             elite_candidates=2, elite_episodes=1, generations=2, max_episode_frames=120,
                             noise_length=1 << 22, seed=3)
        run = run_mod.start(tmp_path / algo, config, RunOptions(workers=1, slots=4), cache_dir=noise_cache)
        list(run_mod.train(run))
        folders.append(run.folder)
    r = invoke("report", *folders, "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert [(x["algo"], x["source"]) for x in doc["runs"]] == [("ga", "log"), ("rs", "log")]
    assert invoke("plot", *folders, "-o", tmp_path / "c.png").exit_code == 0


def test_rank_sum_with_five_runs_a_side_gives_the_p_value(tmp_path):
    ga = [make_run(tmp_path, f"ga-{s}", seed=s, eval_mean=10.0 + s) for s in range(5)]
    rs = [make_run(tmp_path, f"rs-{s}", algo="rs", seed=s, eval_mean=float(s)) for s in range(5)]
    (t,) = tables.build_report(load_runs(ga + rs)).ranksums
    assert t.testable and t.p_value == ranksums([10.0, 11, 12, 13, 14], [0.0, 1, 2, 3, 4]).pvalue and t.statistic > 0


def _with_config(folder, **changes):
    doc = json.loads((folder / "config.json").read_text())
    doc["config"].update(changes)
    (folder / "config.json").write_text(json.dumps(doc))
    return folder


def test_runs_of_different_configurations_are_not_pooled(invoke, tmp_path):
    small = [_with_config(make_run(tmp_path, f"small-{s}", seed=s, eval_mean=1.0), population=4) for s in range(2)]
    big = [_with_config(make_run(tmp_path, f"big-{s}", seed=s, eval_mean=9.0), population=64) for s in range(2)]
    rep = tables.build_report(load_runs(small + big))
    assert rep.algos == ["ga (population=4)", "ga (population=64)"]
    assert [rep.labels[a] for a in rep.algos] == ["GA (population=4)", "GA (population=64)"]
    assert rep.medians["ALE/Frostbite"] == {"ga (population=4)": 1.0, "ga (population=64)": 9.0}
    lines = curves.build_lines(load_runs(small + big))
    assert [(line.label, line.runs) for line in lines] == [("GA (population=4)", 2), ("GA (population=64)", 2)]
    rep = tables.build_report(load_runs(small + big, labels=[("tiny", "*small-*"), ("large", "big-*")]))
    assert [rep.labels[a] for a in rep.algos] == ["large", "tiny"]
    r = invoke("report", *small, *big, "--markdown", "--label", "tiny=*small-*")
    assert r.exit_code == 0, r.output
    assert parse_markdown_tables(r.output)[1][0] == ["game", "GA", "tiny"]  # the rest is one configuration


def test_plot_and_report_skip_what_is_not_a_finished_run_with_one_warning(invoke, two_games, tmp_path):
    junk = tmp_path / "junk"
    junk.mkdir()
    empty = make_run(tmp_path, "empty")
    (empty / "log.jsonl").write_text("")
    for args in (("report", "--json"), ("plot", "-o", tmp_path / "c.png")):
        r = invoke(*args[:1], *two_games, junk, empty, *args[1:])
        assert r.exit_code == 0, r.output
        warnings = r.stderr.splitlines()
        assert len(warnings) == 2 and all(w.startswith("deepga: warning: skipping ") for w in warnings)
        assert str(junk) in warnings[0] and "no generation yet" in warnings[1]
    assert len(json.loads(invoke("report", *two_games, junk, "--json").stdout)["runs"]) == 11


def test_runs_lists_state_progress_and_best(invoke, tmp_path):
    root = tmp_path / "runs"
    make_run(root, "done", elite_scores=(1.0, 5.0))  # 2 x 10,000 frames of a 10^6 budget: stopped
    _with_config(make_run(root, "limited", elite_scores=(1.0, 2.0, 3.0)), generations=3)
    _with_config(make_run(root, "spent", elite_scores=(1.0,), frames_per_generation=10**6), frames=10**6)
    empty = make_run(root, "empty")
    (empty / "log.jsonl").write_text("")
    (root / "not-a-run").mkdir()
    r = invoke("runs", root, "--json")
    assert r.exit_code == 0, r.output
    got = {Path(d["folder"]).name: (d["state"], d["generation"], d["best_score"]) for d in json.loads(r.output)}
    assert got == {"done": ("stopped", 2, 5.0), "limited": ("finished", 3, 3.0), "spent": ("finished", 1, 1.0),
                   "empty": ("empty", 0, None)}
    r = invoke("runs", root)
    lines = r.output.splitlines()
    assert r.exit_code == 0 and lines[0].split() == ["run", "env", "algo", "seed", "gen", "frames", "budget", "best", "state"]
    assert len(lines) == 5 and lines[1].split()[-1] == "stopped" and lines[1].split()[0].endswith("done")


def test_maze_picture_has_coordinate_ticks_and_names_the_image_maze(tmp_path):
    run = make_maze_run(tmp_path)
    ax = maze_plot.maze_figure(run)[0].axes[0]
    assert ax.get_title().startswith("Hard Maze,") and len(ax.get_xticks()) > 2 and ax.get_xlabel()
    doc = json.loads((run / "config.json").read_text())
    doc["env"]["id"] = "deepga/ImageHardMaze-v0"
    (run / "config.json").write_text(json.dumps(doc))
    assert maze_plot.maze_figure(run)[0].axes[0].get_title().startswith("Image Hard Maze,")
