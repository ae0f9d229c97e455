"""`deepga runs`: the run folders under a folder, each with its env, algorithm, progress and state.

A run folder is one holding a ``config.json`` that `deepga train` wrote.  Its
state: *finished* (the frame budget or generation limit is spent), *stopped*
(generations done, budget left: interrupted, or still running), or *empty*
(no finished generation yet).  Only complete log lines count.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from deepga_cli.errors import ConfigError
from deepga_cli.genome import runlog

SKIP_DIRS = ("behaviors", "tensorboard", "wandb")  # what a run folder holds besides its files


@dataclass(frozen=True)
class RunStatus:
    """One run folder at a glance."""

    folder: Path
    env: str
    algo: str
    seed: int | None
    generation: int  # finished generations
    frames: int  # game frames spent
    budget_frames: int | None
    budget_generations: int | None  # --generations, when the run has a generation limit too
    best_score: float | None  # the best elite's re-evaluation mean so far
    state: str  # "finished", "stopped" or "empty"

    def to_json(self) -> dict:
        return {"folder": str(self.folder), "env": self.env, "algo": self.algo, "seed": self.seed,
                "generation": self.generation, "frames": self.frames, "budget_frames": self.budget_frames,
                "budget_generations": self.budget_generations, "progress": self.progress,
                "best_score": self.best_score, "state": self.state}

    @property
    def progress(self) -> float | None:
        """The share of the budget spent: of the frames or of the generation limit, whichever ends the run first."""
        shares = [done / limit for done, limit in ((self.frames, self.budget_frames),
                                                   (self.generation, self.budget_generations)) if limit]
        return min(1.0, max(shares)) if shares else None


def run_status(folder) -> RunStatus | None:
    """The folder's state, or None when it holds no run config.json."""
    folder = Path(folder)
    try:
        doc = json.loads((folder / "config.json").read_text())
        config = doc["config"]
        env = str(doc.get("env", {}).get("id") or config["env"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    records = runlog.read(folder / "log.jsonl", strict=False)  # a damaged log shows what it holds before the damage
    last = records[-1][1] if records else None
    generation = last["generation"] if last else 0  # whole numbers: `runlog` reads only such records
    frames = last["frames"] if last else 0
    budget, limit = config.get("frames"), config.get("generations")
    if not last:
        state = "empty"
    elif (budget is not None and frames >= budget) or (limit is not None and generation >= limit):
        state = "finished"
    else:
        state = "stopped"
    best = last.get("best_score") if last else None
    return RunStatus(folder, env, str(config.get("algo", "?")), config.get("seed"), generation, frames, budget,
                     limit, None if best is None else float(best), state)


def find_runs(root) -> list[RunStatus]:
    """`root` itself if it is a run folder, else every run folder below it, in path order."""
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"{root} is not a folder; give the folder that holds run folders (default: runs)")
    own = run_status(root)
    if own is not None:
        return [own]
    found = []
    for config in sorted(root.rglob("config.json")):
        if any(part in SKIP_DIRS for part in config.relative_to(root).parts[:-1]):
            continue
        status = run_status(config.parent)
        if status is not None:
            found.append(status)
    return found
