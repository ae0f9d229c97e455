"""Input normalisation statistics from random policies (Such et al. 2018, SI "Humanoid Locomotion").

"To stabilize training, we normalize each dimension of the input by
subtracting its mean and dividing by its standard deviation, which are
computed from executing 10,000 random policies in the environment."
`compute_obs_stats` does that once, before training:

  - policy i is the fresh initialisation ``Genome(offset_i)``, decoded with
    `init_params`; the offsets are drawn from the named stream
    ``stream(seed, "obs-stats", 0)`` in [0, len(table) - n_params], as the
    strategies draw theirs;
  - it plays one episode, reset seed ``episode_seeds(seed, "obs-stats", 0, i, 1)``,
    acting on the RAW observations (there are no statistics yet);
  - the statistics are over every observation a policy acted on: each
    episode's reset observation and the observation after each step but the
    last (the paper's code saved the same ones: ``obs.append(ob)`` before
    each ``env.step``);
  - mean and POPULATION standard deviation per dimension over all those
    steps of all episodes, sums in float64; the variance is floored at
    ``STD_FLOOR ** 2 = 1e-2``, exactly the floor of the paper's code
    (es_distributed/es.py, ``RunningStat.std``: ``sqrt(max(sumsq / count -
    mean**2, 1e-2))``), so a constant dimension (Humanoid has several) is
    divided by 0.1, not by 0. The paper's code also started its sums at a
    count of 0.01 (an "eps" against dividing by zero); that changes nothing
    measurable after 10,000 episodes and is left out.

How the network then uses them (``(obs - mean) / std``, and the paper's code
clipped the result to [-5, 5]) is the policy's business, not this module's.

Determinism. The episodes are work items of the training evaluators (one
`EpisodeRunner` per worker, inline or in processes): many policies play at
once in the slots of each worker (`n_slots`), a finished slot refilled at
once with the next policy. An episode's trajectory depends only on its seed
and its actions (the slot contract) and a policy's actions only on its own
weights and observations, so the runner sums each episode's observations in
step order inside the episode, and the episodes' sums are added here in
policy order. The result is therefore the same bytes for any `n_slots` and
any number of workers (tests/test_envs_gym.py checks it).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from deepga_cli.engine.backends import make_evaluator
from deepga_cli.engine.evaluator import WorkerSetup
from deepga_cli.engine.seeding import episode_seeds, stream
from deepga_cli.engine.worker import Episode, one_torch_thread
from deepga_cli.envs.registry import EnvSpec, env_info
from deepga_cli.errors import ConfigError
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.decode import check_offsets
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseTable

STD_FLOOR = 0.1  # the paper's code floored the variance at 1e-2: no dimension is divided by less than 0.1
PAPER_POLICIES = 10_000  # random policies the paper ran for its Humanoid statistics
MIN_BATCH = 2  # rows per forward: torch's batched matmul takes another path for one row alone, other bits

Progress = Callable[[int, int], None]  # (episodes done, episodes in all)




def policy_offsets(arch: Architecture, table: NoiseTable, n_policies: int, seed: int) -> np.ndarray:
    """The init offsets of the `n_policies` random policies: int64, from stream (seed, "obs-stats", 0)."""
    check_offsets(Genome(0), arch.n_params, table)  # a clear error if the table is shorter than the network
    return stream(seed, "obs-stats", 0).integers(0, len(table) - arch.n_params + 1, size=n_policies)


def compute_obs_stats(
    spec: EnvSpec, arch: Architecture, table: NoiseTable, n_policies: int, seed: int, max_frames: int,
    n_slots: int = 32, progress: Progress | None = None, workers: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and standard deviation of the observations of random policies.

    Args:
        spec: an env with 1-D float observations (the mujoco family).
        arch: the policy network, built for that env's observation and action sizes.
        table: the noise table the initialisations index.
        n_policies: random policies, one episode each (the paper: 10,000).
        seed: the run seed; it fixes the policies and the episodes.
        max_frames: episode cap in the env's frames (MuJoCo: steps).
        n_slots: episodes played side by side per worker; the result does not depend on it.
        workers: evaluation processes (1: this process); the result does not depend on it either.
        progress: called with (episodes done, n_policies) as episodes end.

    Returns:
        ``(mean, std)``, float32 arrays of shape ``arch.input_shape``; std is at least `STD_FLOOR`.

    Raises:
        ConfigError: the network does not fit the env, or n_policies / n_slots < 1.

    Example:
        >>> arch = mlp(input_shape=(348,), n_outputs=17)
        >>> mean, std = compute_obs_stats(resolve_env("Humanoid"), arch, table, 10_000, seed=1, max_frames=1000)
        >>> x = (obs - mean) / std
    """
    info = env_info(spec)
    if info.obs_dtype != "float32" or len(info.obs_shape) != 1:
        raise ConfigError(
            f"input statistics need 1-D float observations; {spec.id!r} observes {info.obs_dtype} {info.obs_shape}"
        )
    if tuple(arch.input_shape) != tuple(info.obs_shape) or arch.n_outputs != info.n_outputs:
        raise ConfigError(
            f"network {arch.name!r} takes {tuple(arch.input_shape)} and gives {arch.n_outputs} outputs, but {spec.id!r}"
            f" observes {tuple(info.obs_shape)} and takes {info.n_outputs}; build it for this env"
        )
    if n_policies < 1 or n_slots < 1:
        raise ConfigError(f"n_policies and n_slots must be at least 1, got {n_policies} and {n_slots}")
    offsets = policy_offsets(arch, table, n_policies, seed)
    n_slots = min(n_slots, n_policies)
    n_workers = min(workers, n_policies)
    # MIN_BATCH rows at least: the forward shapes these statistics were always computed with.
    setup = WorkerSetup(spec, arch, None if table.path is None else str(table.path), table.identity, n_slots,
                        max_frames, obs_stats=True, min_rows=MIN_BATCH, group=1)
    items = [Episode(i, Genome(int(o)), episode_seeds(seed, "obs-stats", 0, i, 1)[0]) for i, o in enumerate(offsets)]
    dim = info.obs_shape[0]
    total_sum, total_sq, total_n = np.zeros(dim), np.zeros(dim), 0
    finished: dict[int, tuple[np.ndarray, np.ndarray, int]] = {}  # episodes ended, not yet added in order
    merged = 0
    with one_torch_thread():
        evaluator = make_evaluator(setup, n_workers, table)
        try:
            for i, _, _, _, sums in evaluator.play(items, []):
                finished[i] = sums
                while merged in finished:  # add episodes in policy order, whichever slot or worker played them
                    s, q, n = finished.pop(merged)
                    total_sum += s
                    total_sq += q
                    total_n += n
                    merged += 1
                if progress is not None:
                    progress(merged, n_policies)
        finally:
            evaluator.close()
    mean = total_sum / total_n
    var = np.maximum(total_sq / total_n - mean * mean, STD_FLOOR**2)
    return mean.astype(np.float32), np.sqrt(var).astype(np.float32)
