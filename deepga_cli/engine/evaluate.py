"""Score a network the way the paper did: many independent test episodes (paper Sec. 4).

The final score of a run is its best elite's mean over 200 episodes, each
with up to 30 random no-ops, capped at 400,000 game frames (test episodes,
unlike training ones, are not counted against the budget).  Episode seeds
derive from `seed` and the episode's index, so a score is reproducible;
workers, slots and chunks only change speed.

Two sources play the same episodes: a genome (.dga), through the training
evaluators, where only seeds cross process boundaries; and fixed weights
(`Net`: a genome decoded here, or an HDF5 file `deepga decode` wrote), through
the workers' own `EpisodeRunner` given the weights instead of a genome.  For the same
genome and seed both give the same scores (tests/test_eval.py).
"""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from deepga_cli.engine.evaluator import EvaluatorError, WorkerSetup, default_workers, make_evaluator
from deepga_cli.engine.seeding import episode_seeds
from deepga_cli.engine.strategies import Task
from deepga_cli.engine.worker import Episode, EpisodeRunner, check_device, one_torch_thread
from deepga_cli.envs import FAMILIES, EnvSpec, env_info, eval_max_frames, resolve_env
from deepga_cli.errors import ConfigError, DeepgaError, WeightsFileError  # noqa: F401 (WeightsFileError: raised by load_net)
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.decode import decode
from deepga_cli.genome.dga import GenomeFile
from deepga_cli.genome.export import H5_SIGNATURE, read_h5
from deepga_cli.genome.noise import NoiseTable

TEST_MAX_FRAMES = FAMILIES["atari"].test_max_frames  # 400,000: the paper's cap of a final Atari test episode

# How each family's test episodes start, for messages.
START_PROTOCOL = {name: family.start for name, family in FAMILIES.items()}


def test_max_frames(spec: EnvSpec) -> int:
    """The cap of a test episode of `spec`: Atari 400,000 game frames (the paper), else the family's episode cap."""
    return eval_max_frames(spec)


H5_SUFFIXES = (".h5", ".hdf5")  # names `deepga decode` writes; other files are read as .dga unless HDF5 inside

Progress = Callable[[int, int], None]  # (episodes done, episodes in all)


@dataclass(frozen=True)
class Scores:
    """Returns and game frames of each test episode, in episode order."""

    scores: tuple[float, ...]
    frames: tuple[int, ...]
    seed: int
    max_frames: int

    def summary(self) -> dict:
        s = np.asarray(self.scores, dtype=np.float64)
        return {
            "episodes": len(s),
            "scores": list(self.scores),
            "frames": int(sum(self.frames)),
            "episode_frames": list(self.frames),
            "mean": float(s.mean()),
            "median": float(np.median(s)),
            "std": float(s.std()),
            "min": float(s.min()),
            "max": float(s.max()),
            "seed": self.seed,
            "max_frames": self.max_frames,
        }


@dataclass(frozen=True, eq=False)
class Net:
    """Fixed weights to play: a decoded genome or an exported HDF5 file."""

    arch: Architecture
    theta: np.ndarray  # float32 (arch.n_params,), in layout order
    env: dict  # {"id": ..., "profile": ...}, as a .dga header records it
    obs_norm: tuple[np.ndarray, np.ndarray] | None = None  # (mean, std) of vector observations


def eval_seeds(seed: int, episodes: int) -> list[int]:
    """Reset seeds of test episodes 0..episodes-1: episode i's seed depends only on (seed, i)."""
    return episode_seeds(seed, "eval-episode", 0, 0, episodes)


def is_h5(path) -> bool:
    """Whether `path` is to be read as an HDF5 export: it starts with the HDF5 signature or is named .h5/.hdf5."""
    with open(path, "rb") as f:
        return f.read(len(H5_SIGNATURE)) == H5_SIGNATURE or Path(path).suffix.lower() in H5_SUFFIXES


def load_net(path) -> Net:
    """An HDF5 file `deepga decode` wrote, read by `export.read_h5` (which trusts nothing in it).

    Raises:
        WeightsFileError: not HDF5, not a deepga export, reaching outside
            itself, or weights that fail their params_sha256.
    """
    w = read_h5(path)
    return Net(w.arch, w.theta, {"id": str(w.attrs["env_id"]), "profile": str(w.attrs["env_profile"])}, w.obs_norm)


def decode_net(gf: GenomeFile, table: NoiseTable) -> Net:
    """The weights of a genome, decoded (the same bytes the workers play)."""
    table.require(gf.noise)
    norm = None if gf.obs_mean is None else (gf.obs_mean, gf.obs_std)
    return Net(gf.arch, decode(gf.genome, gf.arch, table), gf.env, norm)


def env_for(env: dict, arch: Architecture, where: str = "") -> EnvSpec:
    """The environment a file records, checked to be installed and to fit its network.

    Raises the env layer's error (unknown name, missing ale-py or ROM) with
    `where` (the file) in front, or ConfigError when the network's input or
    output does not fit the environment.
    """
    prefix = f"{where}: " if where else ""
    try:
        spec = resolve_env(env["id"], profile=env["profile"])
        info = env_info(spec)
    except DeepgaError as e:
        raise type(e)(f"{prefix}records env {env['id']!r} (profile {env['profile']!r}), which cannot be played: {e}") from None
    if tuple(arch.input_shape) != tuple(info.obs_shape) or arch.n_outputs != info.n_outputs:
        raise ConfigError(f"{prefix}the network takes {tuple(arch.input_shape)} and gives {arch.n_outputs} outputs, but"
                          f" {spec.id} ({spec.profile}) gives {tuple(info.obs_shape)} and takes {info.n_outputs};"
                          " the file does not belong to this environment")
    return spec


def evaluate(gf: GenomeFile, table: NoiseTable, episodes: int, seed: int = 0, max_frames: int = TEST_MAX_FRAMES,
             workers: int = 0, slots: int = 16, device: str = "cpu", progress: Progress | None = None,
             chunk: int | None = None) -> Scores:
    """Play `episodes` test episodes of `gf` in the environment it records.

    Args:
        gf: the genome file; its noise table must be `table`.
        episodes: number of test episodes; episode i's seed is ``eval_seeds(seed, .)[i]``.
        workers: processes (0: one per CPU); slots: episodes per worker at once.
        progress: called with ``(episodes done, episodes)`` before the first
            chunk and after each.
        chunk: episodes per evaluator call (default: one per slot of every
            worker, at least 8). Progress moves once per chunk; the slots of
            a chunk idle while its longest episode finishes. Scores do not
            depend on it.

    Returns:
        The scores and frames of every episode, in episode order.
    """
    table.require(gf.noise)
    check_device(device)
    spec = env_for(gf.env, gf.arch)
    obs_norm = None if gf.obs_mean is None else (gf.obs_mean, gf.obs_std)
    n_workers = min(workers or default_workers(), episodes)
    setup = WorkerSetup(spec, gf.arch, str(table.path), table.identity, min(slots, episodes), max_frames, device, obs_norm)
    seeds = eval_seeds(seed, episodes)
    chunk = chunk or max(n_workers * slots, 8)
    returns: list[float] = []
    frames: list[int] = []
    evaluator = make_evaluator(setup, n_workers, table)
    try:
        if progress is not None:
            progress(0, episodes)
        for lo in range(0, episodes, chunk):
            (outcome,) = evaluator.evaluate([Task(gf.genome, tuple(seeds[lo : lo + chunk]))], [gf.genome])
            returns += outcome.returns
            frames += outcome.frames
            if progress is not None:
                progress(len(returns), episodes)
    finally:
        evaluator.close()
    return Scores(tuple(returns), tuple(frames), seed, max_frames)




_POOL: tuple | None = None  # a pool worker's (runner, weights), built once by `_pool_start`


def _pool_start(net: Net, spec: EnvSpec, n_slots: int, max_frames: int, device: str) -> None:
    global _POOL
    torch.set_num_threads(1)
    _POOL = (net_runner(net, spec, n_slots, max_frames, device), _theta(net))


def _pool_play(episodes: list[tuple[int, int]]) -> list[tuple]:
    runner, theta = _POOL
    return list(runner.run([Episode(i, theta, s) for i, s in episodes]))


def _theta(net: Net) -> np.ndarray:
    return np.ascontiguousarray(net.theta, dtype=np.float32)


def net_runner(net: Net, spec: EnvSpec, n_slots: int, max_frames: int, device: str = "cpu") -> EpisodeRunner:
    """The workers' episode runner for fixed weights (no noise table): same loop, same forward shapes, same bits."""
    return EpisodeRunner(spec, net.arch, None, n_slots, max_frames, device, net.obs_norm)


def evaluate_net(net: Net, episodes: int, seed: int = 0, max_frames: int = TEST_MAX_FRAMES, workers: int = 0,
                 slots: int = 16, device: str = "cpu", progress: Progress | None = None) -> Scores:
    """Play `episodes` test episodes of fixed weights `net`, seeded as `evaluate` seeds them.

    One worker plays in this process and reports every episode; more play
    jobs of up to `slots` episodes in a process pool (each worker gets the
    weights once) and report per job.
    """
    check_device(device)
    spec = env_for(net.env, net.arch)
    seeds = eval_seeds(seed, episodes)
    n_workers = min(workers or default_workers(), episodes)
    n_slots = min(slots, episodes)
    results: dict[int, tuple[float, int]] = {}

    def got(items) -> None:
        for i, r, f, _ in items:
            results[i] = (r, f)
        if progress is not None:
            progress(len(results), episodes)

    if progress is not None:
        progress(0, episodes)
    jobs = list(enumerate(seeds))
    if n_workers == 1:
        runner, theta = net_runner(net, spec, n_slots, max_frames, device), _theta(net)
        try:
            with one_torch_thread():
                for item in runner.run([Episode(i, theta, s) for i, s in jobs]):
                    got([item])
        finally:
            runner.close()
    else:
        job = min(n_slots, -(-episodes // n_workers))  # a job fills a worker's slots, but every worker gets one
        pool = ProcessPoolExecutor(n_workers, mp_context=mp.get_context("spawn"), initializer=_pool_start,
                                   initargs=(net, spec, job, max_frames, device))
        try:
            futures = [pool.submit(_pool_play, jobs[lo : lo + job]) for lo in range(0, episodes, job)]
            for fut in as_completed(futures):
                got(fut.result())
        except BrokenProcessPool:
            raise EvaluatorError("an evaluation worker died (out of memory?); try fewer --workers or --slots") from None
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    ordered = [results[i] for i in range(episodes)]
    return Scores(tuple(r for r, _ in ordered), tuple(f for _, f in ordered), seed, max_frames)
