"""The run loop: frame budget, run folder, atomic checkpoints, exact resume from inside a generation.

A run folder holds ``config.json`` (the resolved config), ``log.jsonl`` (one
record per generation), ``elite.dga`` (the current elite), ``best.dga`` (the
best elite so far by its re-evaluation mean) and ``checkpoint.dga`` (a
population file: parents, elite, best and the loop's state at the start of
the generation being played, plus the results of its episodes finished so
far).  Every file is replaced atomically each generation, in the order
elite, best, checkpoint, log; between generations the checkpoint alone is
rewritten every `checkpoint_every` seconds and when the run is stopped.
Resume trusts the checkpoint, mends the log to match it and plays only the
missing episodes (`generation`), so a run killed at any instant resumes to
the same result as one never killed.

Budget: a generation starts only while fewer than `frames` game frames have
been spent; the generation that crosses the budget is finished (elite
selection included), so a run overshoots by less than one generation.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deepga_cli import __version__
from deepga_cli.engine.config import RunOptions, TrainConfig
from deepga_cli.engine.backends import make_evaluator
from deepga_cli.engine.evaluator import WorkerSetup
from deepga_cli.engine.generation import Partial, play_generation
from deepga_cli.engine.records import GenerationRecord
from deepga_cli.engine.state import from_checkpoint, to_checkpoint
from deepga_cli.engine.provenance import describe
from deepga_cli.engine.strategies import STRATEGIES, Strategy
from deepga_cli.engine.worker import check_device
from deepga_cli.envs import env_info, resolve_env
from deepga_cli.errors import CheckpointWriteError, ConfigError, RunFolderError
from deepga_cli.genome import dga, runlog
from deepga_cli.genome.atomic import fsync_dir, write_atomic
from deepga_cli.genome.noise import (
    DEFAULT_MAX_TABLE_GB,
    GENERATOR,
    NoiseIdentity,
    NoiseSpec,
    NoiseTable,
    open_for,
)
from deepga_cli.policies.registry import build_architecture

RUN_FILES = ("config.json", "log.jsonl", "elite.dga", "best.dga", "checkpoint.dga")
BEHAVIORS_DIR = "behaviors"  # behaviors/g000001.npz ...: where each generation's episodes ended (envs with a BC)
TIMING_KEYS = ("wall_s", "fps", "eta_s")  # the only log fields that differ between identical runs
CHECKPOINT_EVERY_S = 60.0  # default seconds between checkpoints inside a generation (--checkpoint-every)


@dataclass(frozen=True)
class StopPoint:
    """Where a stopped run stopped: `episodes_done` of `episodes_total` episodes of `generation` are saved."""

    generation: int
    episodes_done: int
    episodes_total: int


@dataclass
class Run:
    """A run folder opened for training: its config, strategy and state."""

    folder: Path
    config: TrainConfig
    options: RunOptions
    strategy: Strategy
    table: NoiseTable
    arch: object
    env_spec: object
    frames_total: int = 0
    wall_s: float = 0.0
    obs_norm: tuple | None = None  # (mean, std) float32 input normalisation, stored in every genome
    partial: Partial | None = None  # the episodes finished so far in the generation being played
    boundary: tuple | None = None  # (genomes, state, arrays) of the strategy at the start of that generation
    last_record: dict | None = None  # the log record of the last finished generation
    stopped: StopPoint | None = None  # set when `train` returned because it was asked to stop
    test_episodes: int = 0  # test episodes to score best.dga with once the run ends (recorded in config.json)

    @property
    def run_id(self) -> str:
        return run_id(self.config)


# Config fields added after 0.1.0: left out of the run id while at their default, so older runs keep theirs.
_LATER_FIELDS = {"novelty_k": 25, "archive_p": 0.01, "seed_mode": "plain", "obs_norm_policies": 0}


# What a run computes from its config, beyond the config: bumped when deepga's results change on purpose
# (CHANGELOG), so a run of one version is never continued by another. 1 is left out of the id (older runs keep
# theirs). Each later number, with what changed (the refusal to resume an older run names it):
RESULT_CHANGES = {
    2: "a genome's only episode takes the matrix-vector kernel",
    3: "on a CPU, a genome's only episode sums only the non-zero inputs' weight rows in a big ReLU-fed dense layer",
}
RESULTS = max(RESULT_CHANGES)


def run_id(config: TrainConfig, results: int = RESULTS) -> str:
    """A run's name derived from what it computes, budget aside (so identical runs write identical files)."""
    d = {k: v for k, v in config.to_json().items()
         if k not in ("frames", "generations") and not (k in _LATER_FIELDS and v == _LATER_FIELDS[k])}
    if results > 1:
        d["results"] = results
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]


def _setup(folder: Path, config: TrainConfig, options: RunOptions, cache_dir, progress,
           named: NoiseIdentity | None = None, max_table_gb: float | None = None) -> Run:
    check_device(options.device)
    spec = resolve_env(config.env, profile=config.profile)
    info = env_info(spec)
    arch = build_architecture(config.arch, info.obs_shape, info.n_outputs, output=info.output, init=config.init)
    table = _open_table(folder, config, cache_dir, progress, named, max_table_gb)
    if len(table) < arch.n_params:
        raise ConfigError(
            f"--noise-length {len(table):,} is shorter than the network ({arch.n_params:,} parameters);"
            f" use --noise-length >= {arch.n_params:,}"
        )
    if config.algo == "ns" and not info.bc_dim:
        raise ConfigError(f"--algo ns needs an env whose episodes have a behaviour characteristic; {spec.id} has"
                          " none (the Hard Maze has its final position); use --algo ga or --env HardMaze")
    if config.obs_norm_policies and info.obs_dtype == "uint8":
        raise ConfigError(f"--obs-norm-policies applies to vector observations; {spec.id} observes images;"
                          " use --obs-norm-policies 0")
    strategy = STRATEGIES[config.algo](config, arch.n_params, len(table))
    return Run(folder, config, options, strategy, table, arch, spec)


def _normalisation(run: Run) -> tuple | None:
    """The run's input statistics: from random policies' episodes (the paper's Humanoid set-up), or None."""
    c = run.config
    if not c.obs_norm_policies:
        return None
    from deepga_cli.engine.obs_stats import compute_obs_stats

    return compute_obs_stats(run.env_spec, run.arch, run.table, c.obs_norm_policies, c.seed, c.max_episode_frames,
                             n_slots=run.options.slots, workers=run.options.workers)


@contextmanager
def undo_failed_start(folder: Path, force: bool = False):
    """A run that fails before its first checkpoint leaves no folder behind (a retry then needs no --force).

    A folder that already holds a run (refused without --force) is left as it is."""
    folder = Path(folder)
    existed = folder.exists()
    held = any((folder / f).exists() for f in ("config.json", "log.jsonl", "checkpoint.dga"))
    try:
        yield
    except BaseException:
        if (force or not held) and not (folder / "checkpoint.dga").exists():
            for name in ("config.json", "log.jsonl", "log.csv", "elite.dga", "best.dga"):
                (folder / name).unlink(missing_ok=True)
            for name in ("tensorboard", "wandb", "behaviors"):
                shutil.rmtree(folder / name, ignore_errors=True)
            if not existed and folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
        raise


def _open_table(folder: Path, config: TrainConfig, cache_dir, progress, named: NoiseIdentity | None,
                max_table_gb: float | None) -> NoiseTable:
    """The run's noise table. `train` builds the table its options ask for (max_table_gb None); `resume`
    opens the one the run folder names (`named`, from config.json), building it only up to
    `max_table_gb` and keeping it only if it is that table: a folder is a file read from disk."""
    spec = NoiseSpec(GENERATOR, config.noise_seed, config.noise_length)
    if named is not None and named.spec != spec:
        raise RunFolderError(f"{folder}/config.json names noise table {named.short()} under \"noise\", but its config"
                             f" trains on {spec.short()}; it was edited: restore it, or start a new run")
    by = f"the run in {folder}"
    if named is not None:  # resume: exactly the table the folder names, whatever the limit
        return open_for(named, cache_dir, progress=progress, max_table_gb=max_table_gb, named_by=by)
    return NoiseTable.open(spec, cache_dir, progress=progress, max_table_gb=max_table_gb, named_by=by)


def start(folder, config: TrainConfig, options: RunOptions = RunOptions(), force: bool = False,
          cache_dir=None, progress=None, test_episodes: int = 0) -> Run:
    """Create a run folder (refusing an existing run unless `force`) and return the run."""
    folder = Path(folder)
    existing = [f for f in RUN_FILES if (folder / f).exists()]
    if existing and not force:
        raise RunFolderError(
            f"run folder {folder} already holds a run ({', '.join(existing)});"
            f" continue it with `deepga resume {folder}` or overwrite it with --force"
        )
    if config.profile is None:  # recorded resolved, so the run id never depends on a family default
        config = config.replace(profile=resolve_env(config.env).profile)
    run = _setup(folder, config, options, cache_dir, progress)
    run.test_episodes = test_episodes
    run.obs_norm = _normalisation(run)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        for f in existing:
            (folder / f).unlink()
        if (folder / BEHAVIORS_DIR).is_dir():
            for f in (folder / BEHAVIORS_DIR).glob("g*.npz"):
                f.unlink()
        _write_config(run)
    except OSError as e:
        raise CheckpointWriteError(_io_message(folder, e)) from None
    return run


def _write_config(run: Run) -> None:
    doc = {
        "deepga": __version__,
        "run_id": run.run_id,
        "config": run.config.to_json(),
        "options": {"workers": run.options.workers, "slots": run.options.slots, "device": run.options.device},
        "env": {"id": run.env_spec.id, "profile": run.config.profile},
        "arch": run.arch.to_json(),
        "n_params": run.arch.n_params,
        "noise": run.table.identity.to_json(),
        "test_episodes": run.test_episodes,
        "provenance": describe(),  # the command line, versions and platform of the latest start or resume
    }
    write_atomic(run.folder / "config.json", json.dumps(doc, indent=2, sort_keys=True).encode())


def resume(folder, frames: int | None = None, generations: int | None = None, options: RunOptions | None = None,
           cache_dir=None, progress=None, max_table_gb: float | None = DEFAULT_MAX_TABLE_GB) -> Run:
    """Open a run folder at its last checkpoint; `frames`/`generations` replace the budget.

    A missing noise table the folder names is built only up to `max_table_gb` (None: no limit).
    """
    folder = Path(folder)
    try:
        doc = json.loads((folder / "config.json").read_text())
        config = TrainConfig.from_json(doc["config"])
        named = NoiseIdentity.from_json(doc["noise"]) if "noise" in doc else None
    except FileNotFoundError:
        raise RunFolderError(f"{folder} is not a run folder (no config.json); start one with `deepga train --out {folder}`") from None
    except (ValueError, KeyError, TypeError) as e:
        raise RunFolderError(f"{folder}/config.json is unreadable ({e}); it was not written by deepga train") from None
    changes = {}
    if frames is not None:
        changes["frames"] = frames
    if generations is not None:
        changes["generations"] = generations
    config = config.replace(**changes)
    if options is None:
        o = doc.get("options", {})
        options = RunOptions(workers=o.get("workers", 0), slots=o.get("slots", 16), device=o.get("device", "cpu"))
    older = [r for r in range(1, RESULTS) if doc.get("run_id") == run_id(config, r)]
    if older and doc.get("run_id") != run_id(config):
        since = "; ".join(RESULT_CHANGES[r] for r in range(older[0] + 1, RESULTS + 1))
        raise RunFolderError(f"{folder} was trained by a deepga whose results differ from this one's (results"
                             f" {older[0]}, this deepga computes results {RESULTS}; CHANGELOG: {since}), so it cannot"
                             " be continued exactly; start a new run,"
                             f" or resume it with the deepga that trained it ({doc.get('deepga', 'unknown')})")
    run = _setup(folder, config, options, cache_dir, progress, named, max_table_gb)
    run.test_episodes = int(doc.get("test_episodes", 0))
    ckpt = folder / "checkpoint.dga"
    if ckpt.exists():
        pop = dga.read(ckpt)
        if not isinstance(pop, dga.PopulationFile) or pop.state.get("run_id") != run_id(config):
            raise RunFolderError(f"{ckpt} does not belong to the run in {folder}/config.json")
        run.table.require(pop.noise, "checkpoint")
        arrays = {k: v for k, v in pop.arrays.items() if not k.startswith("partial_")}
        run.strategy.restore(from_checkpoint(run.strategy.selection.state_type, list(pop.genomes),
                                             pop.state["strategy"], arrays))
        run.boundary = _snapshot(run)
        run.obs_norm = None if pop.obs_mean is None else (pop.obs_mean, pop.obs_std)
        run.frames_total = int(pop.state["frames_total"])
        run.wall_s = float(pop.state["wall_s"])
        run.last_record = pop.state.get("last_record")
        run.partial = Partial.from_arrays(run.strategy.generation + 1, pop.arrays)
        _mend_log(folder, run.strategy.generation, pop.state.get("last_record"))
    else:
        run.obs_norm = _normalisation(run)
        _mend_log(folder, 0, None)
    try:
        _write_config(run)
    except OSError as e:
        raise CheckpointWriteError(_io_message(folder, e)) from None
    return run


def _mend_log(folder: Path, generation: int, last_record: dict | None) -> None:
    """Keep the log's complete records up to `generation`; re-add the checkpoint's last one if missing."""
    path = folder / "log.jsonl"
    kept = []  # a line cut short by a kill, or any line that is not a record: it and what follows are dropped
    for line, rec in runlog.read(path, strict=False):
        if rec["generation"] > generation:
            break
        kept.append((line, rec))
    if generation and (not kept or kept[-1][1]["generation"] < generation) and last_record:
        kept.append((json.dumps(last_record, sort_keys=True), last_record))
    write_atomic(path, "".join(line + "\n" for line, _ in kept).encode())


def _io_message(where, e: OSError) -> str:
    return (f"cannot write the run folder {where}: {e.strerror or e} ({e.filename or where});"
            " the previous checkpoint is intact; free space or fix permissions, then `deepga resume`")


def _genome_file(run: Run, genome, score: float, generation: int, role: str) -> dga.GenomeFile:
    meta = {"deepga": __version__, "run_id": run.run_id, "generation": generation, "fitness": score,
            "role": role, "algo": run.config.algo}
    mean, std = run.obs_norm or (None, None)
    return dga.GenomeFile(genome, run.table.identity, run.arch, {"id": run.env_spec.id, "profile": run.config.profile},
                          obs_mean=mean, obs_std=std, meta=meta)


def _snapshot(run: Run) -> tuple:
    """The strategy's state at a generation boundary: what every checkpoint until the next boundary holds."""
    return to_checkpoint(run.strategy.state, run.strategy.name)


def _population_file(run: Run, record: dict | None, wall_s: float) -> dga.PopulationFile:
    """The checkpoint: the strategy at the start of the generation being played, and its finished episodes."""
    genomes, state, arrays = run.boundary
    extra = {}
    doc = {"run_id": run.run_id, "strategy": state, "frames_total": run.frames_total, "wall_s": wall_s,
           "last_record": record}
    if run.partial is not None and run.partial.results:
        extra = run.partial.to_arrays()
        doc["partial"] = {"generation": run.partial.generation, "episodes": len(run.partial.results)}
    mean, std = run.obs_norm or (None, None)
    return dga.PopulationFile(
        tuple(genomes), run.table.identity, run.arch, {"id": run.env_spec.id, "profile": run.config.profile},
        state=doc, obs_mean=mean, obs_std=std, arrays={**arrays, **extra},
        meta={"deepga": __version__, "run_id": run.run_id, "generation": state["generation"]},
    )


def checkpoint_partial(run: Run, wall_s: float) -> None:
    """Rewrite checkpoint.dga alone with the episodes finished so far (the other files change per generation)."""
    try:
        dga.write(run.folder / "checkpoint.dga", _population_file(run, run.last_record, wall_s))
    except OSError as e:
        raise CheckpointWriteError(_io_message(run.folder, e)) from None


def _checkpoint(run: Run, record: GenerationRecord) -> None:
    s = run.strategy
    run.boundary = _snapshot(run)
    run.last_record = record.to_json()
    pop = _population_file(run, run.last_record, run.wall_s)
    folder = run.folder
    try:
        data = s.generation_data()
        if data is not None:
            (folder / BEHAVIORS_DIR).mkdir(exist_ok=True)
            buf = io.BytesIO()
            np.savez(buf, **data)
            write_atomic(folder / BEHAVIORS_DIR / f"g{s.generation:06d}.npz", buf.getvalue())
        dga.write(folder / "elite.dga", _genome_file(run, s.elite, s.elite_score, s.generation, "elite"))
        dga.write(folder / "best.dga", _genome_file(run, s.best, s.best_score, s.best_generation, "best"))
        dga.write(folder / "checkpoint.dga", pop)
        with open(folder / "log.jsonl", "a") as f:
            f.write(json.dumps(run.last_record, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())
        fsync_dir(folder)
    except OSError as e:
        raise CheckpointWriteError(_io_message(folder, e)) from None


def worker_setup(run: Run) -> WorkerSetup:
    """What every worker of `run` needs to play its episodes (only seeds travel after this)."""
    return WorkerSetup(run.env_spec, run.arch, str(run.table.path), run.table.identity, run.options.slots,
                       run.config.max_episode_frames, run.options.device, run.obs_norm, run.options.group)


def budget_left(run: Run) -> bool:
    c = run.config
    if run.frames_total >= c.frames:
        return False
    return c.generations is None or run.strategy.generation < c.generations


def train(run: Run, progress=None, stop=None, checkpoint_every: float = CHECKPOINT_EVERY_S, clock=time.monotonic):
    """Run generations until the budget is spent, yielding one `GenerationRecord` per generation.

    Args:
        progress: called with a `generation.GenerationProgress` after every finished episode.
        stop: a `threading.Event`; once set, the generation in progress is abandoned after its
            finished episodes are checkpointed, `run.stopped` says where, and the iteration ends.
        checkpoint_every: seconds between checkpoints inside a generation.
        clock: seconds, for `checkpoint_every` (tests pass a fake one).
    """
    setup = worker_setup(run)
    if not budget_left(run):
        return
    if run.boundary is None:
        run.boundary = _snapshot(run)

    def first_checkpoint():  # a run stopped or killed in generation 1 keeps its statistics and its episodes
        if not (run.folder / "checkpoint.dga").exists():
            checkpoint_partial(run, run.wall_s)

    evaluator = None
    try:
        while budget_left(run):
            if run.partial is None or run.partial.generation != run.strategy.generation + 1:
                run.partial = Partial(run.strategy.generation + 1)
            if stop is not None and stop.is_set():
                first_checkpoint()
                run.stopped = StopPoint(run.partial.generation, len(run.partial.results),
                                        run.strategy.episodes_in_generation())
                return
            if evaluator is None:  # (a start that fails here leaves no checkpoint: nothing to resume yet)
                evaluator = make_evaluator(setup, run.options.workers, run.table, run.options.ray, stop=stop)
                if stop is not None and stop.is_set():
                    continue  # stopped while the workers started: the check above ends the run
                first_checkpoint()
            t0 = time.perf_counter()
            last = clock()

            def on_episode(p):
                nonlocal last
                if progress is not None:
                    progress(p)
                if clock() - last >= checkpoint_every:
                    checkpoint_partial(run, run.wall_s + time.perf_counter() - t0)
                    last = clock()

            record = play_generation(run.strategy, evaluator, run.partial, run.frames_total, stop, on_episode)
            dt = time.perf_counter() - t0
            run.wall_s += dt
            if record is None:  # stopped: keep what was played, rebuild the strategy from the boundary on resume
                checkpoint_partial(run, run.wall_s)
                run.stopped = StopPoint(run.partial.generation, len(run.partial.results),
                                        run.strategy.episodes_in_generation())
                return
            run.partial = None
            run.frames_total += record.generation_frames
            record = record.replace(frames=run.frames_total, wall_s=round(run.wall_s, 3),
                                    fps=round(record.generation_frames / max(dt, 1e-9), 1))
            _checkpoint(run, record)
            yield record
    finally:
        if evaluator is not None:
            evaluator.close()
