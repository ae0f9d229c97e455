"""What `deepga train` does around the run loop: a config from a file, a start undone when it fails, --dry-run."""

from __future__ import annotations

import json
from pathlib import Path

from deepga_cli.cli.common import plural, print_json
from deepga_cli.engine.config import TrainConfig
from deepga_cli.engine.loggers import LOG_KINDS
from deepga_cli.errors import ConfigError

__all__ = ["LOG_KINDS", "config_from_file", "show_dry_run"]


def config_from_file(path: Path, base: TrainConfig) -> TrainConfig:
    """The config in `path`: a run's config.json (its "config"), or a JSON object of config fields over `base`."""
    try:
        doc = json.loads(Path(path).read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise ConfigError(f"--config {path}: not JSON ({e}); give a run's config.json") from None
    fields = doc.get("config", doc) if isinstance(doc, dict) else None
    if not isinstance(fields, dict):
        raise ConfigError(f"--config {path}: holds no config object; give a run's config.json")
    known = set(TrainConfig.__dataclass_fields__)
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ConfigError(f"--config {path}: unknown config key(s) {unknown}; known keys are {sorted(known)}")
    fields = dict(fields)
    if "sigma_schedule" in fields:
        fields["sigma_schedule"] = tuple((int(g), float(s)) for g, s in fields["sigma_schedule"])
    return base.replace(**fields)


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 2 * 3600:
        return f"{seconds / 60:.0f} min"
    if seconds < 3 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def show_dry_run(config, options, out, cache_dir, con) -> None:
    """Print the resolved config and the estimate; train nothing."""
    from deepga_cli.cli.common import build_progress
    from deepga_cli.engine.dryrun import estimate

    e = estimate(config, options, cache_dir, build_progress(con))
    con.print(f"[bold]deepga train --dry-run[/]: would write {out}")
    print_json(e.config.to_json())
    workers = "one worker per CPU" if not options.workers else plural(options.workers, "worker")
    con.print(f"{e.env_id}: {e.arch} ({e.n_params:,} parameters); measured {plural(e.episodes, 'episode')},"
              f" {e.frames:,} game frames in {e.seconds:.1f} s = {e.fps:,.0f} frames/s"
              f" with {workers} x {plural(options.slots, 'slot')}")
    gens = e.budget_frames / max(e.frames_per_generation, 1)
    con.print(f"budget {e.budget_frames:,} game frames (~{gens:,.0f} generations of ~{e.frames_per_generation:,.0f}):"
              f" about {_duration(e.budget_seconds)} at that rate")
