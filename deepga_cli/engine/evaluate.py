"""Score a network the way the paper did: many independent test episodes (paper Sec. 4).

The final score of a run is its best elite's mean over 200 episodes, each
with up to 30 random no-ops, capped at 400,000 game frames (test episodes,
unlike training ones, are not counted against the budget).  Episode seeds
derive from `seed` and the episode's index, so a score is reproducible;
workers, slots and chunks only change speed.

Two sources play the same episodes through the same evaluators as
training: a genome (.dga), where only seeds cross process boundaries; and
fixed weights (`Net`: a genome decoded here, or an HDF5 file `deepga decode`
wrote), sent once to each worker at start-up.  For the same genome and seed
both give the same scores (tests/test_eval.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from deepga_cli.engine.backends import default_workers, make_evaluator
from deepga_cli.engine.evaluator import WorkerSetup
from deepga_cli.engine.seeding import episode_seeds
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
             workers: int = 0, slots: int = 16, device: str = "cpu", progress: Progress | None = None) -> Scores:
    """Play `episodes` test episodes of `gf` in the environment it records.

    Args:
        gf: the genome file; its noise table must be `table`.
        episodes: number of test episodes; episode i's seed is ``eval_seeds(seed, .)[i]``.
        workers: processes (0: one per CPU); slots: episodes per worker at once.
        progress: called with ``(episodes done, episodes)`` before the first
            episode and after each one ends.

    Returns:
        The scores and frames of every episode, in episode order.
    """
    table.require(gf.noise)
    check_device(device)
    spec = env_for(gf.env, gf.arch)
    obs_norm = None if gf.obs_mean is None else (gf.obs_mean, gf.obs_std)
    setup = WorkerSetup(spec, gf.arch, str(table.path), table.identity, min(slots, episodes), max_frames, device, obs_norm)
    return _play(setup, gf.genome, [gf.genome], table, episodes, seed, workers, progress)


def net_runner(net: Net, spec: EnvSpec, n_slots: int, max_frames: int, device: str = "cpu") -> EpisodeRunner:
    """The workers' episode runner for fixed weights (no noise table): same loop, same forward shapes, same bits."""
    return EpisodeRunner(spec, net.arch, None, n_slots, max_frames, device, net.obs_norm)


def evaluate_net(net: Net, episodes: int, seed: int = 0, max_frames: int = TEST_MAX_FRAMES, workers: int = 0,
                 slots: int = 16, device: str = "cpu", progress: Progress | None = None) -> Scores:
    """Play `episodes` test episodes of fixed weights `net`, seeded as `evaluate` seeds them.

    The same evaluators as a genome's: every worker gets the weights once, at start-up.
    """
    check_device(device)
    spec = env_for(net.env, net.arch)
    setup = WorkerSetup(spec, net.arch, None, None, min(slots, episodes), max_frames, device, net.obs_norm,
                        weights=net.theta)  # made contiguous float32 there, once
    return _play(setup, setup.weights, [], None, episodes, seed, workers, progress)


def _play(setup: WorkerSetup, player, parents, table, episodes: int, seed: int, workers: int,
          progress: Progress | None) -> Scores:
    """Stream the test episodes of `player` (a genome or fixed weights) through an evaluator, in episode order."""
    n_workers = min(workers or default_workers(), episodes)
    items = [Episode(i, player, s, episodes > 1) for i, s in enumerate(eval_seeds(seed, episodes))]
    results: dict[int, tuple[float, int]] = {}
    if progress is not None:
        progress(0, episodes)
    with one_torch_thread():
        evaluator = make_evaluator(setup, n_workers, table)
        try:
            for key, ret, frames, _ in evaluator.play(items, parents):
                results[key] = (ret, frames)
                if progress is not None:
                    progress(len(results), episodes)
        finally:
            evaluator.close()
    ordered = [results[i] for i in range(episodes)]
    return Scores(tuple(r for r, _ in ordered), tuple(f for _, f in ordered), seed, setup.max_frames)
