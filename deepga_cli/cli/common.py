"""Options and helpers shared by the commands: noise table location, console, JSON."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click
from rich.console import Console

from deepga_cli.genome import noise as noise_mod


def console(quiet: bool = False) -> Console:
    """The console commands render to (stdout; `quiet` silences it)."""
    return Console(quiet=quiet, highlight=False, soft_wrap=True)


MAX_TABLE_GB = "deepga.max_table_gb"  # where --max-table-gb leaves its value (click's ctx.meta)


def _keep_max_table_gb(ctx, param, value):
    ctx.meta[MAX_TABLE_GB] = value


def max_table_option(what: str = "the genome"):
    """--max-table-gb: how large a missing table that `what` names deepga builds on its own."""
    return click.option(
        "--max-table-gb",
        type=click.FloatRange(min=0),
        default=noise_mod.DEFAULT_MAX_TABLE_GB,
        show_default=True,
        expose_value=False,
        callback=_keep_max_table_gb,
        help=f"Build a missing table {what} names only up to this size (GB); past it, build it with `deepga noise build`.",
    )


def max_table_gb() -> float:
    """The --max-table-gb of the command running now (its default outside one)."""
    ctx = click.get_current_context(silent=True)
    return ctx.meta.get(MAX_TABLE_GB, noise_mod.DEFAULT_MAX_TABLE_GB) if ctx is not None else noise_mod.DEFAULT_MAX_TABLE_GB


def noise_options(f):
    """--cache-dir and --noise-file, the two ways to point at the noise table, and --max-table-gb."""
    f = max_table_option()(f)
    f = click.option(
        "--noise-file",
        type=click.Path(exists=True, dir_okay=False, path_type=Path),
        default=None,
        help="Use this table file (with its .json identity beside it) instead of the cache.",
    )(f)
    f = click.option(
        "--cache-dir",
        type=click.Path(file_okay=False, path_type=Path),
        envvar="DEEPGA_CACHE_DIR",
        default=None,
        show_envvar=True,
        help="Cache folder for noise tables [default: $XDG_CACHE_HOME/deepga].",
    )(f)
    return f


def build_progress(con: Console):
    """A progress callback for building a noise table (prints to stderr)."""
    state = {"last": -1}

    def cb(done: int, total: int):
        pct = int(100 * done / total)
        if pct // 10 != state["last"] // 10:
            state["last"] = pct
            print(f"building noise table: {pct}% of {total:,} floats", file=sys.stderr, flush=True)

    return cb


def open_table(identity, cache_dir, noise_file, con):
    """The table a genome names, built into the cache on first use if at most --max-table-gb."""
    return noise_mod.open_for(identity, cache_dir, noise_file, progress=build_progress(con), max_table_gb=max_table_gb())


def plural(n: int, word: str) -> str:
    """'1 episode', '2 episodes', '1,000 mutations'."""
    return f"{n:,} {word}{'s' * (n != 1)}"


def print_json(obj) -> None:
    click.echo(json.dumps(obj, indent=2, sort_keys=True))
