"""`deepga eval`: score a genome with the paper's test protocol (paper Sec. 4)."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from deepga_cli.cli.common import console, noise_options, open_table, print_json
from deepga_cli.engine.evaluate import TEST_MAX_FRAMES, evaluate
from deepga_cli.genome import dga


def median_ci95(scores, seed: int) -> tuple[float, float]:
    """95% bootstrap confidence interval of the median (scipy.stats.bootstrap, percentile)."""
    s = np.asarray(scores, dtype=np.float64)
    if len(s) < 2 or np.all(s == s[0]):
        return float(np.median(s)), float(np.median(s))
    from scipy.stats import bootstrap

    res = bootstrap((s,), np.median, confidence_level=0.95, n_resamples=10_000, method="percentile",
                    random_state=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


@click.command("eval")
@click.argument("genome", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--episodes", type=click.IntRange(1), default=200, show_default=True, help="Test episodes to play.")
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=0, show_default=True,
              help="Seed of the episodes' reset no-ops.")
@click.option("--max-frames", type=click.IntRange(1), default=TEST_MAX_FRAMES, show_default=True,
              help="Cap of one test episode in game frames.")
@click.option("--workers", type=click.IntRange(0), default=0, show_default=True, help="Processes (0: one per CPU).")
@click.option("--slots", type=click.IntRange(1, 1024), default=16, show_default=True, help="Episodes per worker at once.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary.")
@noise_options
def eval_cmd(genome, episodes, seed, max_frames, workers, slots, as_json, cache_dir, noise_file):
    """Play GENOME (.dga) for --episodes test episodes in the environment it records and summarise the scores."""
    con = console(as_json)
    gf = dga.read_genome(genome)
    table = open_table(gf.noise, cache_dir, noise_file, con)
    con.print(f"playing {genome} on {gf.env['id']} ({gf.env['profile']}): {episodes} episodes, "
              f"up to 30 random no-ops, cap {max_frames:,} frames ...")
    s = evaluate(gf, table, episodes, seed=seed, max_frames=max_frames, workers=workers, slots=slots).summary()
    s["ci95_median"] = list(median_ci95(s["scores"], seed))
    s["genome"] = str(genome)
    s["env"] = gf.env
    if as_json:
        print_json(s)
        return
    lo, hi = s["ci95_median"]
    con.print(f"score over {s['episodes']} episodes: mean {s['mean']:.1f}, median {s['median']:.1f} "
              f"(95% CI {lo:.1f} to {hi:.1f}), std {s['std']:.1f}, min {s['min']:.1f}, max {s['max']:.1f}; "
              f"{s['frames']:,} game frames")


COMMANDS = [eval_cmd]
