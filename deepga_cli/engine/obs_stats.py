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

Determinism. Many policies play at once in the slots of one env (`n_slots`),
a finished slot refilled at once with the next policy. An episode's
trajectory depends only on its seed and its actions (the slot contract) and
a policy's actions only on its own weights and observations, so each
episode's sums are computed in step order inside the episode, and the
episodes' sums are added in policy order. The result is therefore the same
bytes for any `n_slots` (tests/test_envs_gym.py checks it).
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import closing

import numpy as np
import torch

from deepga_cli.engine.seeding import episode_seeds, stream
from deepga_cli.engine.worker import one_torch_thread
from deepga_cli.envs.registry import EnvSpec, env_info, make_slots
from deepga_cli.errors import ConfigError
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.decode import check_offsets, init_params
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseTable
from deepga_cli.policies.torch_net import BatchedPolicy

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
    n_slots: int = 32, progress: Progress | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and standard deviation of the observations of random policies.

    Args:
        spec: an env with 1-D float observations (the mujoco family).
        arch: the policy network, built for that env's observation and action sizes.
        table: the noise table the initialisations index.
        n_policies: random policies, one episode each (the paper: 10,000).
        seed: the run seed; it fixes the policies and the episodes.
        max_frames: episode cap in the env's frames (MuJoCo: steps).
        n_slots: episodes played side by side; the result does not depend on it.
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
    dim = info.obs_shape[0]
    policy = BatchedPolicy(arch)
    rows = max(n_slots, MIN_BATCH)
    weights = torch.zeros(rows, arch.n_params, dtype=torch.float32)
    obs = np.zeros((rows, dim), dtype=np.float32)
    owner = np.full(n_slots, -1, dtype=np.int64)  # the policy each slot plays
    ep_sum = np.zeros((n_slots, dim))  # float64: the current episode's sums per slot, in step order
    ep_sq = np.zeros((n_slots, dim))
    ep_n = np.zeros(n_slots, dtype=np.int64)
    total_sum, total_sq, total_n = np.zeros(dim), np.zeros(dim), 0
    finished: dict[int, tuple[np.ndarray, np.ndarray, int]] = {}  # episodes ended, not yet added in order
    next_policy = merged = 0

    def add(slots: np.ndarray, x: np.ndarray) -> None:
        x = x.astype(np.float64)
        ep_sum[slots] += x
        ep_sq[slots] += x * x
        ep_n[slots] += 1

    def start(slots: np.ndarray) -> None:
        nonlocal next_policy
        slots = slots[: n_policies - next_policy]
        if slots.size == 0:
            return
        ids = np.arange(next_policy, next_policy + slots.size)
        next_policy += slots.size
        for slot, i in zip(slots.tolist(), ids.tolist()):
            weights[slot] = torch.from_numpy(init_params(arch, table, int(offsets[i])))
        seeds = np.array([episode_seeds(seed, "obs-stats", 0, i, 1)[0] for i in ids.tolist()], dtype=np.int64)
        owner[slots] = ids
        ep_sum[slots], ep_sq[slots], ep_n[slots] = 0.0, 0.0, 0
        first = env.reset_slots(slots, seeds)
        obs[slots] = first
        add(slots, first)

    with closing(make_slots(spec, n_slots, max_frames)) as env, one_torch_thread():
        start(np.arange(n_slots))
        while True:
            live = env.active
            if not live.any():
                break
            actions = policy.act(weights, torch.from_numpy(obs).unsqueeze(1))[:n_slots, 0].numpy()
            new_obs, _, done, _ = env.step(actions)
            obs[:n_slots] = new_obs
            going = np.flatnonzero(live & ~done)
            add(going, new_obs[going])
            ended = np.flatnonzero(done)
            for slot in ended.tolist():
                finished[int(owner[slot])] = (ep_sum[slot].copy(), ep_sq[slot].copy(), int(ep_n[slot]))
            while merged in finished:  # add episodes in policy order, whichever slot played them
                s, q, n = finished.pop(merged)
                total_sum += s
                total_sq += q
                total_n += n
                merged += 1
            if ended.size and progress is not None:
                progress(merged, n_policies)
            start(ended)
    mean = total_sum / total_n
    var = np.maximum(total_sq / total_n - mean * mean, STD_FLOOR**2)
    return mean.astype(np.float32), np.sqrt(var).astype(np.float32)
