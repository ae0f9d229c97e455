"""Run folders read back for reports: config, per-generation log, final score, behaviours.

A run folder is what `deepga train` writes (see `deepga_cli.engine.run`):
``config.json`` and ``log.jsonl`` are required here; ``eval.json`` (a
user's ``deepga eval RUN/best.dga --json > RUN/eval.json``) and
``test.json`` (the test episodes `deepga train` plays at the end) are
optional; ``behaviors/gNNNNNN.npz`` exist for runs on environments with a
behaviour characteristic (the Hard Maze).  This module only reads.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deepga_cli.errors import ConfigError, RunFolderError
from deepga_cli.genome import runlog

# Display names in the paper's words; unknown algorithms show upper-cased.
ALGO_LABELS = {"ga": "GA", "rs": "RS", "ns": "GA-NS"}
ALGO_ORDER = ("ga", "rs", "ns")
METRICS = ("elite_score", "best_score", "train_best")  # log fields a learning curve can plot
# Where a run's final score comes from, most trusted first (paper Sec. 4: best elite, 200 episodes).
SCORE_FILES = ("eval.json", "test.json")
BEHAVIOR_NAME = re.compile(r"^g(\d{6,})\.npz$")


@dataclass(frozen=True)
class RunData:
    """One run folder as reports need it."""

    folder: Path
    env_id: str  # canonical env id, e.g. "ALE/Frostbite"
    algo: str  # "ga", "rs", "ns", ...
    seed: int
    config: dict  # the TrainConfig JSON as written
    log: tuple  # one dict per generation, in order
    group: str = ""  # the runs it is pooled with (`group_runs`): its algorithm, or algorithm and differing options
    group_label: str = ""  # how reports name that group: "GA", "GA (population=24)", or a --label

    @property
    def game(self) -> str:
        return game_name(self.env_id)

    @property
    def key(self) -> str:
        """The group it is pooled in (its algorithm when not grouped)."""
        return self.group or self.algo

    @property
    def label(self) -> str:
        return self.group_label or algo_label(self.algo)


def game_name(env_id: str) -> str:
    """The game's short name of an env id: 'ALE/Frostbite-v5' -> 'Frostbite'."""
    return re.sub(r"-v\d+$", "", env_id.rsplit("/", 1)[-1])


def algo_label(algo: str) -> str:
    return ALGO_LABELS.get(algo, algo.upper())


def algo_sort_key(algo: str):
    """GA, RS, GA-NS first (the paper's order), then the rest alphabetically."""
    return (ALGO_ORDER.index(algo) if algo in ALGO_ORDER else len(ALGO_ORDER), algo)


def _read_json(path: Path, what: str) -> dict:
    try:
        doc = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise RunFolderError(f"{path} is not valid JSON ({e}); {what}") from None
    if not isinstance(doc, dict):
        raise RunFolderError(f"{path} holds a JSON {type(doc).__name__}, not an object; {what}")
    return doc


def load_run(folder) -> RunData:
    """Read a run folder's config and log.

    Raises:
        RunFolderError: the folder lacks config.json or log.jsonl, they are
            not what `deepga train` writes, or the log has no generation yet.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise RunFolderError(f"{folder} is not a folder; give run folders written by `deepga train --out`")
    missing = [f for f in ("config.json", "log.jsonl") if not (folder / f).is_file()]
    if missing:
        raise RunFolderError(f"{folder} is not a run folder (no {' or '.join(missing)});"
                             " give folders written by `deepga train --out`")
    doc = _read_json(folder / "config.json", "it was not written by deepga train")
    try:
        config = doc["config"]
        env_id = str(doc.get("env", {}).get("id") or config["env"])
        algo, seed = str(config["algo"]), int(config["seed"])
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise RunFolderError(f"{folder}/config.json lacks {e} (expected config.algo, config.seed, env.id);"
                             " it was not written by deepga train") from None
    log = [rec for _, rec in runlog.read(folder / "log.jsonl")]
    if not log:
        raise RunFolderError(f"{folder}/log.jsonl has no generation yet; wait for the run's first generation"
                             f" or continue it with `deepga resume {folder}`")
    return RunData(folder, env_id, algo, seed, config, tuple(log))


def load_runs(folders, skipped: list | None = None, labels=()) -> list[RunData]:
    """Read several run folders, grouped by configuration (`group_runs`); a folder given twice is an error.

    Args:
        skipped: if given, a folder that is not a run with a finished generation is left out and
            ``(folder, reason)`` appended here, instead of raising RunFolderError.
        labels: ``(name, glob)`` pairs: runs whose folder matches the glob form the group `name`.
    """
    seen = {}
    runs = []
    for folder in folders:
        key = Path(folder).resolve()
        if key in seen:
            raise ConfigError(f"run folder {folder} is given twice (also as {seen[key]}); it would count twice:"
                              " give each run once")
        seen[key] = folder
        try:
            runs.append(load_run(folder))
        except RunFolderError as e:
            if skipped is None:
                raise
            skipped.append((Path(folder), str(e)))
    if not runs and skipped:
        if len(skipped) == 1:
            raise RunFolderError(skipped[0][1])
        raise RunFolderError(f"none of the {len(skipped)} folders holds a run with a finished generation"
                             f" ({skipped[0][0]}: {skipped[0][1]})")
    if not runs:
        raise ConfigError("no run folders given; name at least one, e.g. `runs/*`")
    return group_runs(runs, labels)


# Config fields that do not make a different configuration: the seed (runs of one config differ by it), and the
# env (each game is its own panel and table row already).
GROUP_IGNORED = ("seed", "env")


def _value(v) -> str:
    return json.dumps(v, sort_keys=True) if isinstance(v, (list, dict)) else str(v)


def group_runs(runs: list[RunData], labels=()) -> list[RunData]:
    """Each run with its group: runs of one algorithm and one configuration (seed and env aside) pool together.

    An algorithm whose runs all share one configuration is one group named by the algorithm ("GA"); otherwise
    each configuration is its own group named by the options that differ ("GA (population=24, sigma=0.01)").
    `labels` ``(name, glob)`` put the runs whose folder (path or name) matches the glob in the group `name` first.
    """
    def matches(run: RunData, pattern: str) -> bool:
        return fnmatch.fnmatch(str(run.folder), pattern) or fnmatch.fnmatch(run.folder.name, pattern)

    def labelled(run: RunData) -> str | None:
        return next((name for name, pattern in labels if matches(run, pattern)), None)

    for name, pattern in labels:  # a glob that matches nothing is a typo, not an empty group
        if not any(matches(r, pattern) for r in runs):
            shown = ", ".join(str(r.folder) for r in runs[:3]) + (", ..." if len(runs) > 3 else "")
            raise ConfigError(f"--label {name}={pattern} matches none of the runs ({shown}); the glob is matched"
                              " against each folder as given and against its name, e.g. --label 'GA small=*small-*'")
    configs: dict[str, dict[str, dict]] = {}  # algo -> config key -> config
    for run in runs:
        if labelled(run) is None:
            c = {k: v for k, v in run.config.items() if k not in GROUP_IGNORED}
            configs.setdefault(run.algo, {})[json.dumps(c, sort_keys=True)] = c
    out = []
    for run in runs:
        name = labelled(run)
        if name is not None:
            out.append(dataclasses.replace(run, group=f"label:{name}", group_label=name))
            continue
        variants = configs[run.algo]
        if len(variants) == 1:
            out.append(dataclasses.replace(run, group=run.algo, group_label=algo_label(run.algo)))
            continue
        mine = {k: v for k, v in run.config.items() if k not in GROUP_IGNORED}
        keys = sorted({k for c in variants.values() for k in c})
        differing = [k for k in keys if len({_value(c.get(k)) for c in variants.values()}) > 1]
        text = ", ".join(f"{k}={_value(mine.get(k))}" for k in differing)
        out.append(dataclasses.replace(run, group=f"{run.algo} ({text})", group_label=f"{algo_label(run.algo)} ({text})"))
    return out


def group_sort_key(run: RunData):
    """Groups in the paper's algorithm order, then by name (--label groups after the algorithms)."""
    if run.key.startswith("label:"):
        return (1, (0, ""), run.key)
    return (0, algo_sort_key(run.algo), run.key)


def curve(run: RunData, metric: str = "elite_score") -> tuple[np.ndarray, np.ndarray]:
    """Cumulative game frames and `metric` of each generation (float64 arrays)."""
    if metric not in METRICS:
        raise ConfigError(f"metric must be one of {METRICS}, got {metric!r}")
    try:
        frames = np.array([r["frames"] for r in run.log], dtype=np.float64)
        values = np.array([np.nan if r[metric] is None else r[metric] for r in run.log], dtype=np.float64)
    except KeyError:
        raise RunFolderError(f"{run.folder}/log.jsonl has records without {metric!r};"
                             f" choose another --metric ({', '.join(METRICS)})") from None
    except (TypeError, ValueError) as e:
        raise RunFolderError(f"{run.folder}/log.jsonl has a non-numeric {metric!r} or frames ({e})") from None
    return frames, values


@dataclass(frozen=True)
class FinalScore:
    """A run's final score and where it came from."""

    run: RunData
    score: float
    source: str  # "eval.json", "test.json" or "log"
    episodes: int | None  # test episodes behind the score (None for the log's best_score)
    detail: str  # one human line: what the score is


def final_score(run: RunData) -> FinalScore:
    """The paper's final score of a run (Sec. 4): mean test score of the best elite.

    Taken from ``eval.json`` if present, else ``test.json``, else the log's
    last ``best_score`` (the best elite's mean over its re-evaluation
    episodes during training; an optimistic stand-in, not a test score).
    """
    for name in SCORE_FILES:
        path = run.folder / name
        if path.is_file():
            doc = _read_json(path, f"write it with `deepga eval {run.folder}/best.dga --json > {path}`")
            try:
                mean, episodes = float(doc["mean"]), int(doc["episodes"])
            except (KeyError, TypeError, ValueError) as e:
                raise RunFolderError(f"{path} lacks a numeric {e} (an eval summary has mean and episodes);"
                                     f" rewrite it with `deepga eval {run.folder}/best.dga --json > {path}`") from None
            genome = Path(str(doc.get("genome", "?"))).name
            return FinalScore(run, mean, name, episodes, f"mean of {episodes} test episodes of {genome}")
    last = run.log[-1]
    if last.get("best_score") is None:
        raise RunFolderError(f"{run.folder} has no eval.json, test.json or best_score in its log;"
                             f" score it with `deepga eval {run.folder}/best.dga --json > {run.folder}/eval.json`")
    return FinalScore(run, float(last["best_score"]), "log", None,
                      f"best elite's re-evaluation mean (generation {last.get('best_generation', '?')})")


# --- behaviours (novelty search on the Hard Maze) ---

BEHAVIOR_ARRAYS = {"population": 2, "fitness": 1, "novelty": 1, "parents": 1, "elite": 1, "archive": 2}


def behavior_generations(folder) -> list[int]:
    """The generations that have a ``behaviors/gNNNNNN.npz`` file, in order."""
    d = Path(folder) / "behaviors"
    if not d.is_dir():
        return []
    return sorted(int(m.group(1)) for p in d.iterdir() if (m := BEHAVIOR_NAME.match(p.name)))


def load_behaviors(folder, generation: int) -> dict[str, np.ndarray]:
    """One generation's behaviour arrays (population, fitness, novelty, parents, elite, archive)."""
    path = Path(folder) / "behaviors" / f"g{generation:06d}.npz"
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: np.asarray(z[k]) for k in z.files}
    except FileNotFoundError:
        raise RunFolderError(f"{path} does not exist; choose a generation that has a behaviors file") from None
    except (ValueError, OSError, EOFError) as e:
        raise RunFolderError(f"{path} is not a readable .npz file ({e})") from None
    missing = sorted(set(BEHAVIOR_ARRAYS) - set(data))
    if missing:
        raise RunFolderError(f"{path} lacks the arrays {missing}; it holds {sorted(data)}")
    for name, ndim in BEHAVIOR_ARRAYS.items():
        a = data[name]
        if name == "archive" and a.size == 0:
            data[name] = a = a.reshape(0, 2)
        bad_width = name in ("population", "archive") and a.shape[1:] != (2,)
        if a.ndim != ndim or bad_width or (name == "elite" and a.shape != (2,)):
            raise RunFolderError(f"{path}: array {name!r} has shape {a.shape}, expected "
                                 f"{'(n, 2)' if ndim == 2 else '(2,)' if name == 'elite' else '(n,)'}")
    n = len(data["population"])
    for name in ("fitness", "novelty"):
        if len(data[name]) != n:
            raise RunFolderError(f"{path}: {name!r} has {len(data[name])} values for {n} individuals in 'population'")
    p = data["parents"]
    if p.size and (p.min() < -1 or p.max() >= n):
        raise RunFolderError(f"{path}: parent indices must be -1 or in [0, {n}), got {p.min()}..{p.max()}")
    return data


def load_elites(folder, generations) -> np.ndarray:
    """The elite's final (x, y) of each of `generations` (reads only that array of each file), shape (n, 2)."""
    out = []
    for g in generations:
        path = Path(folder) / "behaviors" / f"g{g:06d}.npz"
        try:
            with np.load(path, allow_pickle=False) as z:
                out.append(np.asarray(z["elite"], dtype=np.float64).reshape(2))
        except (KeyError, ValueError, OSError, EOFError) as e:
            raise RunFolderError(f"{path} has no readable (2,) array 'elite' ({e})") from None
    return np.array(out, dtype=np.float64).reshape(-1, 2)
