"""The evaluation worker: decode from cached parents, play episodes in vector env slots.

One `EpisodeRunner` per worker process (or inline): it keeps the current
parents decoded (`ParentCache`), so an offspring costs one vector add, written
straight into its slot's row of the weight matrix; every step runs one batched
forward of all slots, each with its own weights; a slot whose episode ends is
refilled at once with the next episode, so no slot waits for the longest one.
An episode's outcome depends only on (genome, reset seed): never on the slot,
the worker or what else runs (DESIGN.md invariant 2).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from deepga_cli.envs import make_slots
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.decode import ParentCache
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseTable
from deepga_cli.policies.torch_net import BatchedPolicy, obs_to_input


@dataclass(frozen=True)
class Episode:
    """One episode to play: `key` says where its result goes."""

    key: tuple[int, int]  # (task index, episode index)
    genome: Genome
    seed: int


class EpisodeRunner:
    """Plays episodes of many genomes at once in `n_slots` environment slots."""

    def __init__(self, env_spec, arch: Architecture, table: NoiseTable, n_slots: int, max_frames: int,
                 device: str = "cpu", obs_norm=None):
        self.arch, self.table, self.n_slots = arch, table, n_slots
        self.cache = ParentCache(arch, table, capacity=64, threads=1)
        self.slots = make_slots(env_spec, n_slots, max_frames)
        self.policy = BatchedPolicy(arch, device)
        self.device = device
        self.weights = np.zeros((n_slots, arch.n_params), dtype=np.float32)
        self._weights_t = torch.from_numpy(self.weights)
        if device != "cpu":
            self._weights_t = self._weights_t.to(device)
        self.obs_norm = None  # (mean, std) tensors applied to vector observations
        if obs_norm is not None:
            self.obs_norm = tuple(torch.as_tensor(np.asarray(a), dtype=torch.float32, device=device) for a in obs_norm)

    def set_parents(self, parents) -> None:
        """Keep exactly these genomes decoded (the current generation's parents)."""
        self.cache.keep_only(parents)

    def _load(self, slot: int, genome: Genome) -> None:
        self.cache.get(genome, out=self.weights[slot])
        if self.device != "cpu":
            self._weights_t[slot].copy_(torch.from_numpy(self.weights[slot]))

    def _input(self, obs) -> torch.Tensor:
        x = obs_to_input(obs, self.device)
        if self.obs_norm is not None:
            mean, std = self.obs_norm
            x = (x - mean) / std
        return x.unsqueeze(1)  # (K, M=1, ...)

    def run(self, episodes, more=None):
        """Play `episodes` (and those `more()` returns when asked) and yield ``(key, return, frames)``.

        `more` is called whenever slots are free and the local queue is empty;
        it returns a list of further episodes, or an empty list when there are none.
        """
        pending = deque(episodes)
        free = list(range(self.n_slots - 1, -1, -1))
        key_of: dict[int, tuple] = {}
        ret = np.zeros(self.n_slots, dtype=np.float64)
        frames = np.zeros(self.n_slots, dtype=np.int64)
        obs = np.zeros((self.n_slots,) + tuple(self.slots.obs_shape), dtype=self.slots.obs_dtype)
        exhausted = more is None
        while True:
            if free and not pending and not exhausted:
                got = more()
                pending.extend(got)
                exhausted = not got
            new = []
            while free and pending:
                ep = pending.popleft()
                slot = free.pop()
                self._load(slot, ep.genome)
                key_of[slot] = ep.key
                ret[slot] = 0.0
                frames[slot] = 0
                new.append((slot, ep.seed))
            if new:
                idx = np.array([s for s, _ in new], dtype=np.int64)
                obs[idx] = self.slots.reset_slots(idx, np.array([s for _, s in new], dtype=np.int64))
            if not key_of:
                if pending or not exhausted:
                    continue
                return
            with torch.inference_mode():
                actions = self.policy.act(self._weights_t, self._input(obs))[:, 0].cpu().numpy()
            obs, rewards, done, used = self.slots.step(actions)
            for slot in list(key_of):
                ret[slot] += rewards[slot]
                frames[slot] += used[slot]
                if done[slot]:
                    yield key_of.pop(slot), float(ret[slot]), int(frames[slot])
                    free.append(slot)

    def close(self) -> None:
        self.slots.close()
