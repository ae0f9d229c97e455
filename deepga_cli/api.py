"""deepga from Python: load, inspect, decode, export and evaluate genomes; train and resume runs; ask/tell.

The `deepga` commands call the same engine functions these do, so a run
trained here is the run `deepga train` would write, byte for byte, in the
same run folder (config.json, log.jsonl, elite.dga, best.dga,
checkpoint.dga), and `deepga resume` / `deepga report` take it.  See
docs/python-api.md.

Example:
    >>> import deepga_cli.api as dg
    >>> config = dg.preset("hard-maze", generations=3, population=20, truncation=5)
    >>> run = dg.train(config, "runs/maze", on_generation=lambda r: print(r["generation"], r["elite_score"]))
    >>> dg.evaluate("runs/maze/best.dga", episodes=1).summary()["mean"]
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from deepga_cli.engine import run as _run
from deepga_cli.engine.config import RunOptions, TrainConfig
from deepga_cli.engine.evaluate import Net, Scores, evaluate_net, load_net
from deepga_cli.engine.evaluate import evaluate as _evaluate_genome
from deepga_cli.engine.evaluate import test_max_frames
from deepga_cli.engine.backends import make_evaluator
from deepga_cli.engine.evaluator import WorkerSetup
from deepga_cli.engine.loggers import LOG_KINDS, as_dict, for_run
from deepga_cli.engine.netexport import PolicyNet, policy_net
from deepga_cli.engine.presets import PRESETS
from deepga_cli.engine.strategies import STRATEGIES, Outcome, Strategy, Task
from deepga_cli.engine.weight_formats import FORMATS, format_for
from deepga_cli.errors import ConfigError, DeepgaError
from deepga_cli.genome import dga
from deepga_cli.genome.decode import decode as _decode
from deepga_cli.genome.dga import GenomeFile
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import (
    DEFAULT_MAX_TABLE_GB,
    GENERATOR,
    PAPER_LENGTH,
    PAPER_SEED,
    NoiseSpec,
    NoiseTable,
    open_for,
)
from deepga_cli.genome.summary import genome_summary

__all__ = [
    "TrainConfig", "RunOptions", "PRESETS", "preset", "GenomeFile", "Genome", "NoiseTable", "Net", "Scores",
    "PolicyNet", "Strategy", "Task", "Outcome", "DeepgaError", "LOG_KINDS", "FORMATS",
    "load_genome", "inspect", "noise_table", "decode", "policy", "export", "evaluate",
    "train", "resume", "network", "strategy", "evaluator",
]

Callback = Callable[[dict], "bool | None"]  # a generation's record; return False to stop after it


def preset(name: str = "atari", **changes) -> TrainConfig:
    """A preset's config (`deepga train --preset NAME`) with `changes` applied, e.g. ``preset("quickstart", seed=3)``."""
    if name not in PRESETS:
        raise ConfigError(f"preset {name!r} is not known; choose one of {sorted(PRESETS)}")
    unknown = sorted(set(changes) - set(TrainConfig.__dataclass_fields__))
    if unknown:
        raise ConfigError(f"preset({name!r}, ...): unknown config field(s) {unknown}; the fields are"
                          f" {sorted(TrainConfig.__dataclass_fields__)}")
    return PRESETS[name].replace(**changes)


def load_genome(path) -> GenomeFile:
    """A .dga genome file (a population file is an error): seeds, architecture, noise identity, env, meta."""
    return dga.read_genome(path)


def inspect(path) -> dict:
    """What `deepga info --json` prints about a .dga file."""
    data = Path(path).read_bytes()
    return genome_summary(Path(path), data, dga.loads(data, str(path)))


def noise_table(genome: GenomeFile | None = None, length: int | None = None, cache_dir=None, noise_file=None,
                build_missing: bool = True) -> NoiseTable:
    """The noise table a genome names (or the paper's table's first `length` values), built into the cache once."""
    if genome is not None:
        return open_for(genome.noise, cache_dir, noise_file)
    spec = NoiseSpec(GENERATOR, PAPER_SEED, length or PAPER_LENGTH)
    return NoiseTable.open(spec, cache_dir, build_missing=build_missing)


def _genome(genome) -> GenomeFile:
    return genome if isinstance(genome, GenomeFile) else load_genome(genome)


def decode(genome, table: NoiseTable | None = None, cache_dir=None, arch=None) -> np.ndarray:
    """The genome's flat float32 weights (layout `arch.tensors()`), bit-identical to every decoder here.

    `genome` is a .dga path, a `GenomeFile`, or a bare `Genome` (a strategy's task) with `arch` and `table`.
    """
    if isinstance(genome, Genome):
        if arch is None or table is None:
            raise ConfigError("decoding a bare Genome needs its arch= and table= (a GenomeFile carries both)")
        return _decode(genome, arch, table)
    gf = _genome(genome)
    table = table or noise_table(gf, cache_dir=cache_dir)
    table.require(gf.noise)
    return _decode(gf.genome, gf.arch, table)


def policy(genome, table: NoiseTable | None = None, cache_dir=None) -> PolicyNet:
    """The genome's network as a plain torch module taking raw observations (`PolicyNet`)."""
    gf = _genome(genome)
    norm = None if gf.obs_mean is None else (gf.obs_mean, gf.obs_std)
    return policy_net(gf.arch, decode(gf, table, cache_dir), norm)


def export(genome, path, fmt: str | None = None, table: NoiseTable | None = None, cache_dir=None) -> dict:
    """Write the decoded network to `path` (.h5, .npz, .onnx or .pt, or `fmt`); returns the export attributes."""
    import hashlib

    from deepga_cli.engine.netexport import write_weights

    fmt = format_for(path, fmt)
    if isinstance(genome, GenomeFile):
        gf, digest = genome, hashlib.sha256(dga.dumps_genome(genome)).hexdigest()
    else:
        data = Path(genome).read_bytes()
        gf, digest = dga.expect_genome(dga.loads(data, str(genome)), str(genome)), hashlib.sha256(data).hexdigest()
    return write_weights(path, gf, decode(gf, table, cache_dir), digest, fmt)


def evaluate(genome, episodes: int = 200, seed: int = 0, max_frames: int | None = None, workers: int = 1,
             slots: int = 16, device: str = "cpu", table: NoiseTable | None = None, cache_dir=None) -> Scores:
    """Test episodes of a genome (.dga path or `GenomeFile`) or of fixed weights (an HDF5 path or `Net`).

    The same episodes, seeds and scores as `deepga eval GENOME --episodes N --seed S`.
    """
    from deepga_cli.engine.evaluate import env_for, is_h5

    if isinstance(genome, Net) or (not isinstance(genome, GenomeFile) and is_h5(genome)):
        net = genome if isinstance(genome, Net) else load_net(genome)
        cap = max_frames or test_max_frames(env_for(net.env, net.arch))
        return evaluate_net(net, episodes, seed, cap, workers, slots, device)
    gf = _genome(genome)
    table = table or noise_table(gf, cache_dir=cache_dir)
    cap = max_frames or test_max_frames(env_for(gf.env, gf.arch))
    return _evaluate_genome(gf, table, episodes, seed, cap, workers, slots, device)


def _log_kinds(log) -> tuple[str, ...]:
    """`log` as a tuple of sinks ("csv" alone counts as one), refused before the run folder is written if unknown."""
    kinds = (log,) if isinstance(log, str) else tuple(log)
    unknown = [k for k in kinds if k not in LOG_KINDS]
    if unknown:
        raise ConfigError(f"log={log!r}: {unknown[0]!r} is not a logger; choose from {', '.join(LOG_KINDS)}")
    return kinds


def _drive(run: _run.Run, on_generation: Callback | None, log) -> _run.Run:
    with for_run(log, run) as loggers:
        for record in _run.train(run):
            loggers.log(record)
            if on_generation is not None and on_generation(as_dict(record)) is False:  # a dict, as log.jsonl has it
                break
    return run


def train(config: TrainConfig, folder, options: RunOptions = RunOptions(workers=1), on_generation: Callback | None = None,
          log=(), force: bool = False, cache_dir=None) -> _run.Run:
    """Train `config` into run folder `folder` (as `deepga train --out FOLDER`) until its budget is spent.

    Args:
        config: what the run computes (`TrainConfig`, or `preset(...)`).
        options: how fast (workers, slots, device); never what is computed.
        on_generation: called with each generation's record (the dict log.jsonl holds)
            after its checkpoint is written; returning False stops the run there
            (`resume` continues it, to the same result).
        log: extra sinks, any of `LOG_KINDS` ("csv", "tensorboard", "wandb"), or one as a string.
        force: overwrite a run already in `folder`.

    Returns:
        The `Run`: ``run.strategy`` (elite, best, generation), ``run.frames_total``, ``run.folder``.
    """
    log = _log_kinds(log)
    with _run.undo_failed_start(folder, force):  # a start that fails (a sink, a cluster) leaves no folder, as the CLI
        run = _run.start(folder, config, options, force=force, cache_dir=cache_dir)
        return _drive(run, on_generation, log)


def resume(folder, frames: int | None = None, generations: int | None = None, options: RunOptions | None = None,
           on_generation: Callback | None = None, log=(), cache_dir=None,
           max_table_gb: float | None = DEFAULT_MAX_TABLE_GB) -> _run.Run:
    """Continue the run in `folder` from its checkpoint (as `deepga resume`), optionally with a new budget.

    A missing noise table the folder names is built only up to `max_table_gb` GB (None: no limit).
    """
    log = _log_kinds(log)
    run = _run.resume(folder, frames, generations, options, cache_dir=cache_dir, max_table_gb=max_table_gb)
    return _drive(run, on_generation, log)


def network(config: TrainConfig):
    """The `Architecture` `config` trains: its --arch sized to its environment's observations and actions."""
    from deepga_cli.envs import env_info, resolve_env
    from deepga_cli.policies.registry import build_architecture

    info = env_info(resolve_env(config.env, profile=config.profile))
    return build_architecture(config.arch, info.obs_shape, info.n_outputs, output=info.output, init=config.init)


def strategy(config: TrainConfig, n_params: int, table_length: int) -> Strategy:
    """A fresh ask/tell strategy of `config.algo` for a network of `n_params` weights on a table of `table_length`.

    ``tasks = s.ask()`` gives the genomes to play (each with its episode seeds);
    ``s.tell([Outcome(returns, frames), ...])`` takes one outcome per task and
    returns the generation's record when a generation ends (None between its
    two phases: population, then elite re-evaluation).
    """
    return STRATEGIES[config.algo](config, n_params, table_length)


class evaluator:  # noqa: N801  (a function-like context manager)
    """deepga's own evaluator for `config`'s environment: ``evaluate(tasks, parents) -> outcomes``.

    Example:
        >>> with dg.evaluator(config, table, arch) as ev:
        ...     outcomes = ev.evaluate(s.ask(), s.parents)
    """

    def __init__(self, config: TrainConfig, table: NoiseTable, arch, options: RunOptions = RunOptions(workers=1)):
        from deepga_cli.envs import resolve_env

        spec = resolve_env(config.env, profile=config.profile)
        setup = WorkerSetup(spec, arch, str(table.path), table.identity, options.slots, config.max_episode_frames,
                            options.device, None, options.group)
        self._ev = make_evaluator(setup, options.workers, table, options.ray)

    def evaluate(self, tasks: list[Task], parents: list[Genome]) -> list[Outcome]:
        return self._ev.evaluate(tasks, parents)

    def close(self) -> None:
        self._ev.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
