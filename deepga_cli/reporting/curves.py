"""Learning curves over runs: the median and its 95% bootstrap band (paper SI Fig. "GA and RS across generations").

For each game and algorithm, every run's curve (the current elite's score
against cumulative game frames) is put on a common grid of game frames
step-wise: the value at frame f is that of the last generation finished at or
before f (the elite the run had at that point).  The grid runs from the
latest first generation among the runs (so every run has an elite at every
point) to the latest last generation; a run that stopped earlier keeps its
last elite's value to the end (its result does not change after it stops;
runs of one budget stop within one generation of each other).  The line is
the median over the runs at each grid point and the band the 95%
percentile-bootstrap interval of that median (scipy.stats.bootstrap, 10,000
resamples, a fixed seed so a figure is reproducible); with one run there is
no band.  matplotlib is imported inside the functions (a bare `Figure`,
rendered by Agg, never pyplot) so that `deepga --help` stays fast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deepga_cli.errors import ConfigError, DeepgaError, DependencyMissingError
from deepga_cli.genome.atomic import write_atomic
from deepga_cli.reporting.runs import RunData, curve, game_name, group_sort_key

GRID_POINTS = 200  # points of the common frame grid per line: smooth at figure width, cheap to bootstrap
BOOTSTRAP_RESAMPLES = 10_000  # as `deepga eval`'s confidence interval of the median
BOOTSTRAP_SEED = 0
FORMATS = {".png": "png", ".svg": "svg"}
# Colour per algorithm (matplotlib's tab10); other algorithms take the next colours in order.
ALGO_COLORS = {"ga": "tab:blue", "rs": "tab:orange", "ns": "tab:green"}
_SPARE_COLORS = ("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
METRIC_LABELS = {"elite_score": "score of the current elite", "best_score": "score of the best elite so far",
                 "train_best": "best training score of the generation"}


@dataclass(frozen=True)
class Line:
    """One algorithm's curve on one game: grid, median and band over its runs."""

    env_id: str
    algo: str  # the group's algorithm
    runs: int
    frames: np.ndarray  # (G,) grid of game frames
    median: np.ndarray  # (G,) median over the runs at each point
    low: np.ndarray  # (G,) band; NaN with fewer than 2 runs
    high: np.ndarray
    label: str = ""  # the group's name ("GA", "GA (population=24)", a --label)
    group: str = ""  # the group's key (runs.RunData.key)


def step_values(frames: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """A step function at `grid`: value i from frames[i] on, the last one forever; NaN before frames[0]."""
    idx = np.searchsorted(frames, grid, side="right") - 1
    out = values[np.maximum(idx, 0)].astype(np.float64)
    out[idx < 0] = np.nan
    return out


def median_band(values: np.ndarray, confidence: float = 0.95, n_resamples: int = BOOTSTRAP_RESAMPLES,
                seed: int = BOOTSTRAP_SEED) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median over axis 0 and its percentile-bootstrap interval, ignoring NaN (a run not covering a point).

    Args:
        values: (runs, points) with NaN where a run has no value.
    Returns:
        (median, low, high), each (points,); NaN where no run (median) or
        fewer than two runs (band) cover a point.
    """
    from scipy.stats import bootstrap

    values = np.asarray(values, dtype=np.float64)
    covered = ~np.isnan(values)
    median = np.full(values.shape[1], np.nan)
    low, high = median.copy(), median.copy()
    # Columns covered by the same set of runs are bootstrapped together (usually all of them at once).
    masks, which = np.unique(covered.T, axis=0, return_inverse=True)
    for m, mask in enumerate(masks):
        cols = np.flatnonzero(which.reshape(-1) == m)
        data = values[np.ix_(mask, cols)]
        if len(data) == 0:
            continue
        median[cols] = np.median(data, axis=0)
        if len(data) < 2:
            continue
        res = bootstrap((data,), np.median, axis=0, vectorized=True, confidence_level=confidence,
                        n_resamples=n_resamples, method="percentile", batch=1000, rng=np.random.default_rng(seed))
        low[cols], high[cols] = res.confidence_interval.low, res.confidence_interval.high
    return median, low, high


def build_lines(runs: list[RunData], metric: str = "elite_score", points: int = GRID_POINTS) -> list[Line]:
    """One `Line` per (game, algorithm), games and algorithms in display order."""
    groups: dict[tuple[str, str], list] = {}
    first: dict[str, RunData] = {}
    for run in runs:
        groups.setdefault((run.env_id, run.key), []).append(curve(run, metric))
        first.setdefault(run.key, run)
    lines = []
    for (env_id, key), curves in sorted(groups.items(), key=lambda kv: (game_name(kv[0][0]), group_sort_key(first[kv[0][1]]))):
        lo = max(f[0] for f, _ in curves)
        hi = max(f[-1] for f, _ in curves)
        grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
        matrix = np.stack([step_values(f, v, grid) for f, v in curves])
        lines.append(Line(env_id, first[key].algo, len(curves), grid, *median_band(matrix), label=first[key].label,
                          group=key))
    return lines


def _color(algo: str, spare: dict) -> str:
    if algo in ALGO_COLORS:
        return ALGO_COLORS[algo]
    if algo not in spare:
        spare[algo] = _SPARE_COLORS[len(spare) % len(_SPARE_COLORS)]
    return spare[algo]


def curves_figure(runs: list[RunData], metric: str = "elite_score", title: str | None = None):
    """The learning-curves figure: one panel per game, one colour per algorithm.

    Args:
        runs: loaded run folders (`runs.load_runs`).
        metric: the log field on the y-axis (`runs.METRICS`).
        title: the figure's title; default none (each panel names its game).
    Returns:
        a matplotlib Figure (Agg), not yet saved.

    Example:
        >>> fig = curves_figure(load_runs(["runs/a", "runs/b"]))
        >>> save_figure(fig, "curves.png")
    """
    require_matplotlib()
    from matplotlib.figure import Figure  # a bare Figure renders with Agg; no pyplot, no global backend
    from matplotlib.ticker import EngFormatter

    lines = build_lines(runs, metric)
    games = list(dict.fromkeys(line.env_id for line in lines))
    ncols = min(len(games), 4)
    nrows = math.ceil(len(games) / ncols)
    fig = Figure(figsize=(4.2 * ncols, 3.3 * nrows + (0.4 if title else 0)), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    spare: dict = {}
    for ax, env_id in zip(axes.flat, games):
        for line in (x for x in lines if x.env_id == env_id):
            color = _color(line.group, spare)
            label = f"{line.label} ({line.runs} {'run' if line.runs == 1 else 'runs'})"
            style = "o" if len(line.frames) == 1 else "-"  # one point in time: every run has one generation
            ax.plot(line.frames, line.median, style, color=color, lw=1.6, label=label)
            if np.any(~np.isnan(line.low)):
                ax.fill_between(line.frames, line.low, line.high, color=color, alpha=0.25, lw=0)
        ax.set_title(game_name(env_id))
        ax.set_xlabel("game frames")
        ax.set_ylabel("score")
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small", loc="best")
    for ax in list(axes.flat)[len(games):]:
        ax.set_visible(False)
    what = METRIC_LABELS.get(metric, metric)
    default = f"median {what} over runs,\n95% bootstrap band" if ncols == 1 else f"median {what} over runs, 95% bootstrap band"
    fig.suptitle(title or default, fontsize="medium" if not title else "large")
    return fig


def figure_format(path) -> str:
    """'png' or 'svg' from the output's suffix; ConfigError for anything else."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ConfigError(f"output {path} has suffix {suffix or '(none)'!r}; the suffix picks the format:"
                          f" use {' or '.join(FORMATS)} (e.g. -o curves.png)")
    return FORMATS[suffix]


def save_figure(fig, path) -> Path:
    """Write `fig` to `path` atomically in the format its suffix names; returns the path."""
    import io

    path = Path(path)
    fmt = figure_format(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=150)
    try:
        write_atomic(path, buf.getvalue())
    except OSError as e:
        raise DeepgaError(f"cannot write {path}: {e.strerror or e}; choose a folder that exists and that"
                               " you can write to") from None
    return path


def require_matplotlib() -> None:
    """DependencyMissingError naming the pip extra when matplotlib is not installed."""
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:
        raise DependencyMissingError("figures need matplotlib, which is not installed;"
                                     " install it with `pip install 'deepga[report]'`")
