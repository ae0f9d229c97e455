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
from contextlib import contextmanager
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

    key: object  # e.g. (task index, episode index)
    genome: Genome | np.ndarray  # a genome, or fixed float32 weights (`deepga eval net.h5`)
    seed: int

NORM_CLIP = 5.0  # normalised inputs are clipped to [-5, 5], as the paper's code did


@contextmanager
def one_torch_thread():
    """torch on one thread while playing, as the evaluation workers run (results never depend on it; two threads
    on two busy cores were ~10x slower), restoring the caller's setting afterwards."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


class EpisodeRunner:
    """Plays episodes of many genomes at once in `n_slots` environment slots."""

    def __init__(self, env_spec, arch: Architecture, table: NoiseTable | None, n_slots: int, max_frames: int,
                 device: str = "cpu", obs_norm=None):
        self.arch, self.table, self.n_slots = arch, table, n_slots
        self.cache = None if table is None else ParentCache(arch, table, capacity=64, threads=1)  # None: weights only
        self.slots = make_slots(env_spec, n_slots, max_frames)
        self.bc_dim = int(getattr(self.slots, "bc_dim", 0))  # slots with behaviours define bc_dim and behaviors()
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

    def _load(self, row: int, genome) -> None:
        if isinstance(genome, np.ndarray):
            self.weights[row] = genome
        else:
            self.cache.get(genome, out=self.weights[row])
        if self.device != "cpu":
            self._weights_t[row].copy_(torch.from_numpy(self.weights[row]))

    def _move_row(self, src: int, dst: int) -> None:
        self.weights[dst] = self.weights[src]
        if self.device != "cpu":
            self._weights_t[dst].copy_(self._weights_t[src])

    def _input(self, obs) -> torch.Tensor:
        x = obs_to_input(obs, self.device)
        if self.obs_norm is not None:
            mean, std = self.obs_norm
            x = torch.clamp((x - mean) / std, -NORM_CLIP, NORM_CLIP)
        return x.unsqueeze(1)  # (K, M=1, ...)

    def run(self, episodes, more=None, on_step=None):
        """Play `episodes` (and those `more()` returns when asked) and yield ``(key, return, frames, behavior)``.

        `behavior` is the episode's behaviour characteristic (a tuple of
        floats, e.g. the Hard Maze's final (x, y)) when the slots offer one
        (``slots.bc_dim``), else None.

        `more` is called whenever slots are free and the local queue is empty;
        it returns a list of further episodes, or an empty list when there are none.
        `on_step(slots)`, if given, is called after every step (videos).

        Weight rows are kept compact: the episodes in play own rows ``[0, k)``
        (``slot_of[r]`` is row r's env slot), so each step's forward covers
        only live episodes; a finished episode's row is refilled by the last
        row (one copy per episode, not per step).
        """
        pending = deque(episodes)
        free = list(range(self.n_slots - 1, -1, -1))  # env slots without an episode
        slot_of: list[int] = []  # row -> env slot
        key_of: list[tuple] = []  # row -> result key
        ret = np.zeros(self.n_slots, dtype=np.float64)  # by env slot
        frames = np.zeros(self.n_slots, dtype=np.int64)
        obs = np.zeros((self.n_slots,) + tuple(self.slots.obs_shape), dtype=self.slots.obs_dtype)
        if self.arch.output == "argmax":
            actions = np.zeros(self.n_slots, dtype=np.int64)
        else:
            actions = np.zeros((self.n_slots, self.arch.n_outputs), dtype=np.float32)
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
                self._load(len(slot_of), ep.genome)
                slot_of.append(slot)
                key_of.append(ep.key)
                ret[slot] = 0.0
                frames[slot] = 0
                new.append((slot, ep.seed))
            if new:
                idx = np.array([s for s, _ in new], dtype=np.int64)
                obs[idx] = self.slots.reset_slots(idx, np.array([s for _, s in new], dtype=np.int64))
            k = len(slot_of)
            if not k:
                if pending or not exhausted:
                    continue
                return
            live = np.asarray(slot_of, dtype=np.int64)
            with torch.inference_mode():
                out = self.policy.act(self._weights_t[:k], self._input(obs[live]))[:, 0]
            actions[live] = out.cpu().numpy()
            obs, rewards, done, used = self.slots.step(actions)
            if on_step is not None:
                on_step(self.slots)
            ret[live] += rewards[live]
            frames[live] += used[live]
            ended = live[done[live]]
            bcs = {}
            if self.bc_dim and len(ended):
                bcs = dict(zip(ended.tolist(), self.slots.behaviors(ended).tolist()))
            for row in range(k - 1, -1, -1):  # backwards, so moving the last row never skips one
                slot = slot_of[row]
                if done[slot]:
                    bc = bcs.get(slot)
                    yield key_of[row], float(ret[slot]), int(frames[slot]), None if bc is None else tuple(bc)
                    free.append(slot)
                    last = len(slot_of) - 1
                    if row != last:
                        self._move_row(last, row)
                        slot_of[row], key_of[row] = slot_of[last], key_of[last]
                    slot_of.pop()
                    key_of.pop()

    def close(self) -> None:
        self.slots.close()
