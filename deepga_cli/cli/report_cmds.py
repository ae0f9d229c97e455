"""`deepga plot`, `deepga report` and `deepga plot-maze`: figures and tables from run folders."""

from __future__ import annotations

from pathlib import Path

import click

from deepga_cli.cli.common import console, plural, print_json
from deepga_cli.errors import ConfigError
from deepga_cli.reporting import curves, listing, maze_plot, tables
from deepga_cli.reporting.runs import METRICS, game_name, load_runs

# Files are let through so that `runs/*` with a stray file beside the folders skips it with a warning.
_RUNS = click.argument("runs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))


def _figure_path(ctx, param, value):
    """-o must end in .png or .svg: the suffix picks the format."""
    try:
        curves.figure_format(value)
    except ConfigError as e:
        raise click.BadParameter(str(e)) from None
    return value


def _labels(ctx, param, value):
    """--label NAME=GLOB, repeatable: (name, glob) pairs."""
    out = []
    for item in value:
        name, sep, pattern = item.partition("=")
        if not sep or not name or not pattern:
            raise click.BadParameter(f"{item!r} is not NAME=GLOB (example: --label 'GA small=runs/small-*')")
        out.append((name, pattern))
    return tuple(out)


_LABEL = click.option("--label", "labels", multiple=True, callback=_labels, metavar="NAME=GLOB",
                      help="Pool the runs whose folder matches GLOB under NAME (repeatable)"
                           " [default: runs pool by algorithm and configuration, seed aside].")


def _load(runs, labels):
    """The run folders with a finished generation; one warning line on stderr per folder skipped."""
    skipped = []
    data = load_runs(runs, skipped, labels)
    for folder, why in skipped:
        click.echo(f"deepga: warning: skipping {folder}: {why}", err=True)
    return data


def _output(default: str):
    return click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=default,
                        show_default=True, callback=_figure_path,
                        help="Figure file; its suffix (.png or .svg) picks the format.")


@click.command("plot")
@_RUNS
@_output("curves.png")
@click.option("--svg", is_flag=True, help="Also write an SVG copy beside the output (same name, .svg).")
@click.option("--metric", type=click.Choice(METRICS), default="elite_score", show_default=True,
              help="Log field on the y-axis: the current elite's re-evaluation mean, the best elite so far's,"
                   " or the generation's best training score.")
@click.option("--title", default=None, help="Figure title [default: what the lines and bands are].")
@_LABEL
def plot_cmd(runs, output, svg, metric, title, labels):
    """Learning curves of RUNS (run folders): median over runs and 95% bootstrap band, one panel per game.

    Each run is held step-wise on a common grid of game frames (a run's value
    at frame f is its elite after the last generation finished by f).
    """
    data = _load(runs, labels)
    fig = curves.curves_figure(data, metric=metric, title=title)
    written = [curves.save_figure(fig, output)]
    if svg and output.suffix.lower() != ".svg":
        written.append(curves.save_figure(fig, output.with_suffix(".svg")))
    games = len({r.env_id for r in data})
    groups = len({r.key for r in data})
    console().print(f"wrote {' and '.join(map(str, written))}: {plural(games, 'game')}, {plural(groups, 'group')},"
                    f" {plural(len(data), 'run')}")


def _num(x: float) -> str:
    return f"{x:,.1f}"


def _sections(report: tables.Report) -> list[tuple[str, str, list[str], list[list[str]]]]:
    """The report's tables as (title, caption, headers, rows of strings), for any renderer."""
    out = []
    rows = [[s.run.game, s.run.label, str(s.run.seed), _num(s.score), tables.score_label(s),
             str(s.run.folder)] for s in report.scores]
    out.append(("Final score per run", "eval.json or test.json: mean test score of the genome it names; "
                "log best_score: the best elite's re-evaluation mean during training (no test episodes)",
                ["game", "algorithm", "seed", "score", "source", "run"], rows))
    rows = []
    for g in report.games:
        row = [game_name(g)]
        for a in report.algos:
            m = report.medians[g].get(a)
            row.append("-" if m is None else f"{_num(m)} (n={report.counts[g][a]})")
        rows.append(row)
    out.append(("Median final score", "median over runs of the per-run final scores",
                ["game"] + [report.labels[a] for a in report.algos], rows))
    if len(report.algos) > 1:
        rows = [[row[0]] + ["" if c is None else f"{c}/{report.compared[(col, row_algo)]}"
                            for c, col in zip(row[1:], report.algos)]
                for row, row_algo in zip(tables.head_to_head_matrix(report), report.algos)]
        out.append(("Head-to-head", "games on which the column's algorithm has a higher median than the row's"
                    " / games both ran (the paper's convention)", [""] + [report.labels[a] for a in report.algos], rows))
    if report.ranksums:
        rows = [[game_name(r.env_id), f"{report.labels[r.algo_a]} vs {report.labels[r.algo_b]}", f"{r.n_a} vs {r.n_b}"]
                + ([f"{r.statistic:.3f}", f"{r.p_value:.3g}", "*" if r.p_value < 0.05 else ""] if r.testable
                   else ["-", f"not testable (< {tables.MIN_TEST_RUNS} runs a side)", ""])
                for r in report.ranksums]
        out.append(("Wilcoxon rank-sum tests", "two-sided, on per-run final scores (scipy.stats.ranksums);"
                    " statistic > 0: the first algorithm ranks higher; * p < 0.05; no p-value with fewer than"
                    f" {tables.MIN_TEST_RUNS} runs a side",
                    ["game", "comparison", "runs", "statistic", "p-value", ""], rows))
    return out


def _markdown(sections) -> str:
    def line(cells):
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    parts = []
    for title, caption, headers, rows in sections:
        parts += [f"### {title}", "", line(headers), "|" + "|".join(" --- " for _ in headers) + "|"]
        parts += [line(r) for r in rows]
        parts += ["", f"_{caption}_", ""]
    return "\n".join(parts).rstrip() + "\n"


@click.command("report")
@_RUNS
@click.option("--markdown", is_flag=True, help="Print GitHub-flavoured Markdown tables.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable report.")
@_LABEL
def report_cmd(runs, markdown, as_json, labels):
    """The paper's tables from RUNS (run folders): final scores, medians, head-to-head, rank-sum tests.

    A run's final score is the mean in its eval.json (`deepga eval RUN/best.dga
    --json > RUN/eval.json`), else in its test.json, else its log's best_score.
    """
    if markdown and as_json:
        raise click.UsageError("--markdown and --json exclude each other; choose one")
    report = tables.build_report(_load(runs, labels))
    if as_json:
        print_json(report.to_json())
        return
    sections = _sections(report)
    if markdown:
        click.echo(_markdown(sections), nl=False)
        return
    from rich.table import Table

    con = console()
    for title, caption, headers, rows in sections:
        t = Table(title=title, caption=caption, title_justify="left", caption_justify="left")
        for h in headers:
            t.add_column(h, overflow="fold")  # a run folder's full path, never cut to "runs/F…"
        for r in rows:
            t.add_row(*r)
        con.print(t)


@click.command("plot-maze")
@click.argument("run", type=click.Path(exists=True, file_okay=False, path_type=Path))
@_output("maze.png")
@click.option("--generation", type=click.IntRange(1), default=None,
              help="Generation to draw [default: the last with a behaviors file].")
def plot_maze_cmd(run, output, generation):
    """Where RUN's agents end up in the Hard Maze at one generation (population, parents, elites, archive)."""
    fig, g = maze_plot.maze_figure(run, generation)
    curves.save_figure(fig, output)
    console().print(f"wrote {output}: generation {g} of {run}")


@click.command("runs")
@click.argument("folder", type=click.Path(file_okay=False, path_type=Path), default="runs")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def runs_cmd(folder, as_json):
    """List the run folders under FOLDER [default: runs]: env, algorithm, generation, frames, best score, state.

    State: finished (budget spent), stopped (budget left: interrupted or still
    running; `deepga resume` continues it) or empty (no finished generation).
    """
    found = listing.find_runs(folder)
    if as_json:
        print_json([r.to_json() for r in found])
        return
    if not found:
        click.echo(f"no run folders under {folder}")
        return
    rows = [("run", "env", "algo", "seed", "gen", "frames", "budget", "best", "state")]
    for r in found:
        best = "-" if r.best_score is None else f"{r.best_score:,.1f}"
        share = "-" if r.progress is None else f"{100 * r.progress:.0f}%"
        rows.append((str(r.folder), r.env.removeprefix("ALE/"), r.algo, str(r.seed), str(r.generation), f"{r.frames:,}",
                     share, best, r.state))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    right = {3, 4, 5, 6, 7}  # numbers align right
    for row in rows:  # plain aligned lines: whole paths, readable in a pipe as on a terminal
        click.echo("  ".join(c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths))).rstrip())


COMMANDS = [plot_cmd, report_cmd, plot_maze_cmd, runs_cmd]
