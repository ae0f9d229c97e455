"""Per-generation metrics to CSV, TensorBoard and Weights & Biases: the same records as log.jsonl, step = game frames.

`open_loggers(kinds, folder, ...)` opens the sinks `deepga train --log` names
(combinable); each takes every generation's record as `log.jsonl` holds it.
CSV (``log.csv``) keeps every scalar field; TensorBoard (``tensorboard/``,
through ``torch.utils.tensorboard``, pip extra ``deepga[tensorboard]``) and
W&B (pip extra ``deepga[wandb]``; ``WANDB_MODE=offline`` writes only to
``wandb/`` in the run folder) take the numeric fields, with the run's
cumulative game frames as the step.  On resume the CSV is rewritten from the
(mended) log.jsonl before new rows are appended, TensorBoard purges events
past the checkpoint, and W&B continues the run of the same id.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from pathlib import Path

from deepga_cli.errors import ConfigError, DeepgaError, DependencyMissingError
from deepga_cli.genome.atomic import write_atomic

LOG_KINDS = ("csv", "tensorboard", "wandb")


class LoggerError(DeepgaError):
    """A logging sink that cannot start (W&B not logged in, say)."""


def as_dict(record) -> dict:
    """A generation record as a dict (the engine's record may be a dataclass or a dict)."""
    if hasattr(record, "to_json"):  # engine.records.GenerationRecord: its log line's fields
        return record.to_json()
    if dataclasses.is_dataclass(record) and not isinstance(record, type):
        return dataclasses.asdict(record)
    return dict(record)


def scalars(record) -> dict[str, float]:
    """The record's finite numeric fields (no lists, strings, None or booleans)."""
    out = {}
    for k, v in as_dict(record).items():
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out[k] = v
    return out


class CsvLogger:
    """``log.csv``: one row per generation, the columns of the first record (later new fields appended as columns)."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / "log.csv"
        self.rows: list[dict] = []
        log = Path(folder) / "log.jsonl"
        if log.exists():  # a resumed run: the CSV starts as the mended log's copy
            self.rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
        self._write()

    def _columns(self) -> list[str]:
        cols: dict[str, None] = {}
        for r in self.rows:
            for k, v in r.items():
                if not isinstance(v, (list, dict)):
                    cols.setdefault(k)
        first = [c for c in ("generation", "frames") if c in cols]
        return first + [c for c in cols if c not in first]

    def _write(self) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, self._columns(), extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        w.writerows(self.rows)
        write_atomic(self.path, buf.getvalue().encode())

    def log(self, record) -> None:
        self.rows.append(as_dict(record))
        self._write()  # small (a row per generation) and whole after any kill

    def close(self) -> None:
        pass


class TensorBoardLogger:
    """``tensorboard/``: one scalar per numeric field, step = cumulative game frames."""

    def __init__(self, folder: Path, resume_frames: int = 0):
        try:
            import tensorboard  # noqa: F401  (torch.utils.tensorboard needs it)
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise DependencyMissingError("--log tensorboard needs the tensorboard package, which is not installed;"
                                         " install it with `pip install 'deepga[tensorboard]'`") from None
        self.writer = SummaryWriter(str(Path(folder) / "tensorboard"), purge_step=resume_frames or None)

    def log(self, record) -> None:
        values = scalars(record)
        step = int(values["frames"])
        for k, v in values.items():
            if k != "frames":
                self.writer.add_scalar(k, v, global_step=step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


class WandbLogger:
    """A W&B run named after the run folder, its config the run's config.json; step = cumulative game frames."""

    def __init__(self, folder: Path, run_id: str, config: dict, project: str = "deepga"):
        try:
            import wandb
        except ImportError:
            raise DependencyMissingError("--log wandb needs the wandb package, which is not installed;"
                                         " install it with `pip install 'deepga[wandb]'`") from None
        self.wandb = wandb
        try:
            self.run = wandb.init(project=project, name=Path(folder).name, id=run_id, dir=str(folder), config=config,
                                  resume="allow", reinit="create_new")
        except Exception as e:  # not logged in, no network, a bad setting: wandb's own errors vary by version
            raise LoggerError(f"--log wandb: W&B could not start a run ({type(e).__name__}: {e}); log in with"
                              " `wandb login`, or set WANDB_MODE=offline to write only under the run folder") from None

    def log(self, record) -> None:
        values = scalars(record)
        self.run.log(values, step=int(values["frames"]))

    def close(self) -> None:
        self.run.finish()


class Loggers:
    """The sinks `--log` opened; `log(record)` feeds them all."""

    def __init__(self, sinks: list):
        self.sinks = sinks

    def log(self, record) -> None:
        for s in self.sinks:
            s.log(record)

    def close(self) -> None:
        for s in self.sinks:
            s.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def for_run(kinds, run) -> Loggers:
    """The sinks of `kinds` for a `Run` from `run.start`/`run.resume`: W&B gets its config.json as the config."""
    config = json.loads((Path(run.folder) / "config.json").read_text()) if kinds else {}
    return open_loggers(kinds, run.folder, run.run_id, config, run.frames_total)


def open_loggers(kinds, folder, run_id: str = "", config: dict | None = None, resume_frames: int = 0) -> Loggers:
    """The sinks of `kinds` (subset of `LOG_KINDS`) for the run in `folder`.

    Args:
        kinds: e.g. ("csv", "tensorboard"); each at most once.
        run_id: the W&B run id (the run's id and its folder name keep resumes on one W&B run).
        config: what W&B records as the run's config (the run's config.json).
        resume_frames: game frames already spent (a resumed run): TensorBoard events from there on are dropped.
    """
    unknown = sorted(set(kinds) - set(LOG_KINDS))
    if unknown:
        raise ConfigError(f"--log {unknown[0]!r} is not a logger; choose from {', '.join(LOG_KINDS)}")
    folder = Path(folder)
    sinks = []
    try:
        for kind in dict.fromkeys(kinds):
            if kind == "csv":
                sinks.append(CsvLogger(folder))
            elif kind == "tensorboard":
                sinks.append(TensorBoardLogger(folder, resume_frames))
            else:
                wid = f"{folder.name}-{run_id}" if run_id else folder.name
                sinks.append(WandbLogger(folder, "".join(c if c.isalnum() or c in "-_" else "-" for c in wid), config or {}))
    except BaseException:
        Loggers(sinks).close()
        raise
    return Loggers(sinks)
