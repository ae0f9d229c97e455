"""`deepga eval`: score a genome or its decoded network with the paper's test protocol (paper Sec. 4)."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import click
import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from deepga_cli.cli.common import console, noise_options, open_table, plural, print_json
from deepga_cli.errors import ConfigError
from deepga_cli.genome import dga


# Exports `deepga eval` cannot play back (they hold no env record it checks), by suffix.
NOT_PLAYABLE = {".npz": "a .npz export", ".onnx": "an ONNX export", ".pt": "a torch state_dict"}


def median_ci95(scores, seed: int) -> tuple[float, float]:
    """95% bootstrap confidence interval of the median (scipy.stats.bootstrap, percentile)."""
    s = np.asarray(scores, dtype=np.float64)
    if len(s) < 2 or np.all(s == s[0]):
        return float(np.median(s)), float(np.median(s))
    from scipy.stats import bootstrap

    res = bootstrap((s,), np.median, confidence_level=0.95, n_resamples=10_000, method="percentile",
                    random_state=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _video_path(ctx, param, value):
    """--record: a .gif or .mp4 path (the folder is checked before anything is played)."""
    from deepga_cli.engine import record

    if value is not None and value.suffix.lower() not in record.VIDEO_SUFFIXES:
        raise click.BadParameter(f"{value}: {record.unknown_suffix(value)}")
    return value


@contextmanager
def episode_progress(show: bool, console_: Console | None = None):
    """A progress callback ``(done, total)`` drawing a bar on stderr when it is a terminal; a no-op otherwise."""
    err = console_ or Console(stderr=True)
    if not show or not err.is_terminal:
        yield None
        return
    bar = Progress(TextColumn("episodes"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
                   console=err, transient=True)
    task = bar.add_task("eval", total=None)
    with bar:
        yield lambda done, total: bar.update(task, completed=done, total=total)


@click.command("eval")
@click.argument("genome", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--episodes", type=click.IntRange(1), default=200, show_default=True, help="Test episodes to play.")
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=0, show_default=True,
              help="Seed of the episodes' reset no-ops.")
@click.option("--max-frames", type=click.IntRange(1), default=None,
              help="Cap of one test episode in game frames [default: Atari 400,000 (the paper), else the env's episode cap].")
@click.option("--workers", type=click.IntRange(0), default=0, show_default=True, help="Processes (0: one per CPU).")
@click.option("--slots", type=click.IntRange(1, 1024), default=16, show_default=True, help="Episodes per worker at once.")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True,
              help="Where the forward passes run; environments always run on the CPU.")
@click.option("--record", "video", type=click.Path(dir_okay=False, path_type=Path), default=None, callback=_video_path,
              help="Also write test episode 0 as a video (.gif, or .mp4 with deepga[video]); Atari: 210x160 at 15 fps.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary.")
@noise_options
def eval_cmd(genome, episodes, seed, max_frames, workers, slots, device, video, as_json, cache_dir, noise_file):
    """Play GENOME (.dga, or an HDF5 file from `deepga decode`) for --episodes test episodes and summarise the scores.

    An HDF5 file plays its fixed weights (checked against their params_sha256)
    in the environment it records; its scores equal the genome's for the same --seed.
    """
    from deepga_cli.engine import evaluate as ev, record  # here, not at the top: torch loads in seconds

    con = console(as_json)
    if video is not None:
        record.check_target(video)  # before any playing: a bad path fails in a second, not after 200 episodes
    if genome.suffix.lower() in NOT_PLAYABLE:
        raise ConfigError(f"{genome}: deepga eval plays .dga genomes and the HDF5 files `deepga decode` writes, not"
                          f" {NOT_PLAYABLE[genome.suffix.lower()]}; give the genome (.dga), or decode it with"
                          f" `deepga decode GENOME.dga -o {genome.with_suffix('.h5').name}` and eval that")
    if ev.is_h5(genome):
        source, net = "h5", ev.load_net(genome)
        env, table, gf = net.env, None, None
        spec = ev.env_for(env, net.arch, str(genome))
    else:
        source, gf = "dga", dga.read_genome(genome)
        env, net = gf.env, None
        spec = ev.env_for(env, gf.arch, str(genome))  # before the table: an unplayable file fails before a 1 GB build
        table = open_table(gf.noise, cache_dir, noise_file, con)
        table.require(gf.noise)
    max_frames = max_frames or ev.test_max_frames(spec)
    con.print(f"playing {genome} ({source}) on {spec.id} ({spec.profile}): {plural(episodes, 'episode')}, "
              f"{ev.START_PROTOCOL.get(spec.family, 'seeded start')}, cap {max_frames:,} frames ...")
    rec = None
    if video is not None:
        con.print(f"recording episode 0 to {video} ...")
        rec = record.record_episode(net or ev.decode_net(gf, table), spec, video, seed=seed, max_frames=max_frames,
                                    episodes=episodes)
    kw = dict(seed=seed, max_frames=max_frames, workers=workers, slots=slots, device=device)
    with episode_progress(not as_json) as progress:
        if source == "h5":
            scores = ev.evaluate_net(net, episodes, progress=progress, **kw)
        else:
            scores = ev.evaluate(gf, table, episodes, progress=progress, **kw)
    s = scores.summary()
    s["ci95_median"] = list(median_ci95(s["scores"], seed))
    s["genome"] = str(genome)
    s["source"] = source
    s["env"] = env
    if rec is not None:
        s["record"] = {"path": str(rec.path), "score": rec.score, "frames": rec.frames,
                       "video_frames": rec.video_frames, "fps": rec.fps}
    if as_json:
        print_json(s)
        return
    lo, hi = s["ci95_median"]
    con.print(f"score over {plural(s['episodes'], 'episode')}: mean {s['mean']:.1f}, median {s['median']:.1f} "
              f"(95% CI {lo:.1f} to {hi:.1f}), std {s['std']:.1f}, min {s['min']:.1f}, max {s['max']:.1f}; "
              f"{s['frames']:,} game frames")
    if rec is not None:
        con.print(f"wrote {rec.path}: episode 0 (score {rec.score:.1f}, {rec.frames:,} game frames),"
                  f" {rec.video_frames:,} frames at {rec.fps:g} fps")


COMMANDS = [eval_cmd]
