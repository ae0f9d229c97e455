"""The evaluation worker: decode from cached parents, play episodes in vector env slots.

One `EpisodeRunner` per worker process (or inline): it keeps the current
parents decoded (`ParentCache`), so an offspring costs one vector add, written
straight into its slot's row of the weight matrix; every step runs one batched
forward of all slots, each with its own weights; a slot whose episode ends is
refilled at once with the next episode, so no slot waits for the longest one.
An episode's outcome depends only on (genome, reset seed): never on the slot,
the worker or what else runs (docs/design.md, invariant 2).
"""

from __future__ import annotations

from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch

from deepga_cli.engine.calibrate import cache_dir_of
from deepga_cli.envs import make_slots
from deepga_cli.errors import ConfigError
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.decode import ParentCache
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseTable
from deepga_cli.policies import hugepages
from deepga_cli.policies.sparse import BackgroundPolicy
from deepga_cli.policies.torch_net import BatchedPolicy, obs_to_input


@dataclass(frozen=True)
class Episode:
    """One episode to play: `key` says where its result goes."""

    key: object  # e.g. (task index, episode index)
    genome: Genome | np.ndarray  # a genome, or fixed float32 weights (`deepga eval net.h5`)
    seed: int
    # One of several episodes its genome plays in this evaluation (elite re-evaluation, `deepga eval
    # --episodes 30`): such episodes share a weight row and a matrix product, where this machine's GEMM lets
    # rows share (EpisodeRunner.matrix), else they take the matrix-vector kernel of a genome's only episode
    # (BatchedPolicy.forward, vector=True). A property of the task, never of the scheduling, so an outcome
    # depends on its genome, its seed and this alone (docs/design.md, invariant 2).
    several: bool = False


def check_device(device: str) -> None:
    """A ConfigError unless torch can run forward passes on `device` ("cpu" always can)."""
    if device != "cpu" and not torch.cuda.is_available():
        raise ConfigError(f"--device {device} needs a CUDA GPU and a CUDA build of torch, but torch "
                          f"{torch.__version__} sees none; use --device cpu")


def play_rows(arch: Architecture, device: str, n_slots: int, env_spec, cache_dir=None) -> int:
    """How many individuals a worker playing `env_spec` plays at once (each may play several episodes in its row).

    Each step reads the weights of every individual in play, then steps
    their envs. On a CPU, how many big nets' weights are best streamed at
    once, between emulator steps, with every core doing the same, depends on
    the machine, so it is measured once per machine, net and env
    (`deepga_cli.engine.calibrate`; `deepga train --recalibrate` measures
    again); small nets and a GPU fill every slot. Outcomes never depend on it.
    The measurement is kept in `cache_dir`: the cache folder of the run's noise table (`calibrate.cache_dir_of`).
    """
    from deepga_cli.engine.calibrate import individuals_in_play

    if device != "cpu":
        return n_slots
    return individuals_in_play(arch, env_spec, n_slots, cache_dir)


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


def _identity(genome):
    """What makes two episodes' genomes the same individual: the genome itself, or the very weight array."""
    return ("weights", id(genome)) if isinstance(genome, np.ndarray) else genome


def _same(a, b) -> bool:
    return a is b or (type(a) is type(b) and a == b)


def _runs(flags: list[bool]) -> list[tuple[int, int]]:
    """[a, b) ranges of equal consecutive flags: the forwards of one kernel each (usually one range)."""
    cuts = [i for i in range(1, len(flags)) if flags[i] != flags[i - 1]]
    return list(zip([0] + cuts, cuts + [len(flags)]))


class _Lane:
    """Env slots and the weight rows of the individuals playing in them: one forward and one env step per turn.

    A weight row is one individual in play, with up to `group` env slots:
    episodes of the same genome that are `Episode.several` (elite
    re-evaluation, a fitness averaged over episodes, `deepga eval`) share a
    row, so one forward reads its weights once for all of them; a genome's
    only episode has a row to itself and the vector kernel (rows of the two
    kernels are forwarded in separate calls). A forward covers all rows with M = the largest
    row's slot count (a smaller row repeats one of its observations; those
    outputs are dropped); `BatchedPolicy.shared_rows` guarantees an
    observation gets the same bits whatever M, so grouping never changes an
    outcome. Rows stay compact: the individuals in play own rows ``[0, k)``; a
    finished individual's row is refilled by the last row (one copy per
    individual, not per step).
    """

    def __init__(self, runner: EpisodeRunner, env_spec, n_slots: int, max_frames: int):
        self.runner, self.n_slots = runner, n_slots
        self.slots = make_slots(env_spec, n_slots, max_frames)
        arch, device = runner.arch, runner.device
        rows = max(n_slots, runner.min_rows)
        self.weights = hugepages.zeros((rows, arch.n_params))  # streamed every step: 2 MiB pages where offered
        self.weights_t = torch.from_numpy(self.weights) if device == "cpu" else torch.zeros(
            rows, arch.n_params, device=device)
        self.obs = np.zeros((n_slots,) + tuple(self.slots.obs_shape), dtype=self.slots.obs_dtype)
        if arch.output == "argmax":
            self.actions = np.zeros(n_slots, dtype=np.int64)
        else:
            self.actions = np.zeros((n_slots, arch.n_outputs), dtype=np.float32)
        self.free = list(range(n_slots - 1, -1, -1))  # env slots without an episode
        self.row_slots: list[list[int]] = []  # row -> its env slots in play
        self.row_id: list = []  # row -> identity of its genome (to join episodes of the same genome)
        self.row_several: list[bool] = []  # row -> its episodes are `Episode.several` (else: one, the vector kernel)
        self.key = [None] * n_slots  # env slot -> result key
        self.ret = np.zeros(n_slots, dtype=np.float64)
        self.frames = np.zeros(n_slots, dtype=np.int64)
        self.grid = None  # (k, m) env slots of the forward in flight
        self.base = None  # a BackgroundPolicy's per-row background responses (EpisodeRunner sets it up)
        self.out = None  # its outputs: a numpy array (CPU) or a pinned host tensor being filled (GPU)
        self.ready = None  # CUDA event recorded after the outputs' copy to the host
        if runner.obs_stats:  # per slot: float64 sums of the observations its episode acted on, in step order
            dim = int(np.prod(self.slots.obs_shape))
            self.obs_sum, self.obs_sq = np.zeros((n_slots, dim)), np.zeros((n_slots, dim))
            self.obs_n = np.zeros(n_slots, dtype=np.int64)

    def _load(self, row: int, genome) -> None:
        if isinstance(genome, np.ndarray):
            self.weights[row] = genome
        else:
            self.runner.cache.get(genome, out=self.weights[row])
        if self.runner.device != "cpu":
            self.weights_t[row].copy_(torch.from_numpy(self.weights[row]))
        if self.base is not None:
            self.base[row] = self.runner.policy.base(self.weights_t[row : row + 1])[0]

    def _move_row(self, src: int, dst: int) -> None:
        self.weights[dst] = self.weights[src]
        if self.runner.device != "cpu":
            self.weights_t[dst].copy_(self.weights_t[src])
        if self.base is not None:
            self.base[dst] = self.base[src]

    def fill(self, pending: deque, group: int) -> None:
        """Start episodes from `pending` in the free slots."""
        new = []
        while self.free and pending:
            ep = pending[0]
            ident = _identity(ep.genome)
            several = ep.several and self.runner.matrix
            row = next((r for r in range(len(self.row_slots)) if len(self.row_slots[r]) < group and self.row_several[r]
                        and _same(self.row_id[r], ident)), None) if group > 1 and several else None
            if row is None and len(self.row_slots) >= self.runner.max_rows:
                break  # as many individuals in play as their weights may take (`play_rows`)
            pending.popleft()
            slot = self.free.pop()
            if row is None:
                self._load(len(self.row_slots), ep.genome)
                self.row_slots.append([slot])
                self.row_id.append(ident)
                self.row_several.append(several)
            else:
                self.row_slots[row].append(slot)
            self.key[slot] = ep.key
            self.ret[slot] = 0.0
            self.frames[slot] = 0
            if self.runner.obs_stats:
                self.obs_sum[slot], self.obs_sq[slot], self.obs_n[slot] = 0.0, 0.0, 0
            new.append((slot, ep.seed))
        if new:
            idx = np.array([s for s, _ in new], dtype=np.int64)
            self.obs[idx] = self.slots.reset_slots(idx, np.array([s for _, s in new], dtype=np.int64))

    def launch(self) -> None:
        """Start the forward of every row (on a GPU it runs while the caller steps another lane's envs)."""
        runner, k = self.runner, len(self.row_slots)
        m = max(len(r) for r in self.row_slots)
        if runner.obs_stats:
            live = np.array([s for r in self.row_slots for s in r], dtype=np.int64)
            x = self.obs[live].reshape(len(live), -1).astype(np.float64)
            self.obs_sum[live] += x
            self.obs_sq[live] += x * x
            self.obs_n[live] += 1
        rows = self.row_slots + self.row_slots[:1] * (runner.min_rows - k)  # padding rows: outputs dropped
        several = self.row_several + self.row_several[:1] * (runner.min_rows - k)
        self.grid = np.array([r + r[:1] * (m - len(r)) for r in rows], dtype=np.int64)  # (k, m) env slots
        k = len(rows)
        obs = self.obs[self.grid.reshape(-1)]
        with torch.inference_mode():
            x = torch.from_numpy(obs)
            if runner.device != "cpu":  # nothing here waits for the GPU: pinned buffers, asynchronous copies
                x = x.pin_memory().to(runner.device, non_blocking=True)
            x = runner.input(x).reshape(k, m, *runner.arch.input_shape)
            outs = [self._act(x, a, b, not several[a]) for a, b in _runs(several)]
            out = outs[0] if len(outs) == 1 else torch.cat(outs)  # usually one kernel: no copy
            if runner.device == "cpu":
                self.out = out.numpy()
            else:  # the actions come back while the CPU steps the other lane; an event to wait on later
                self.out = torch.empty(out.shape, dtype=out.dtype, pin_memory=True)
                self.out.copy_(out, non_blocking=True)
                self.ready = torch.cuda.Event()
                self.ready.record()
        counts = runner.counts
        counts["forwards"] += len(outs)  # one per kernel: a lane with both kinds of rows makes two calls
        counts["rows"] += k
        counts["observations"] += sum(len(r) for r in self.row_slots)

    def _act(self, x: torch.Tensor, a: int, b: int, vector: bool) -> torch.Tensor:
        """The actions of weight rows [a, b), all of one kernel (a view of the rows: no weights are copied).

        A vector row plays one episode: only its first observation is forwarded, whatever M the
        lane's widest row sets (the repeats' outputs are dropped anyway)."""
        policy, grid, m = self.runner.policy, self.grid[a:b], x.shape[1]
        x = x[a:b, :1] if vector else x[a:b]
        grid = grid[:, :1] if vector else grid
        if self.base is None:
            out = policy.act(self.weights_t[a:b], x, vector=vector)
        else:  # only the windows the robot touches are recomputed: the same bits
            fg = self.slots.foreground(grid.reshape(-1))
            out = policy.act(self.weights_t[a:b], x, vector=vector, foreground=fg, base=self.base[a:b])
        return out.expand(-1, m, *out.shape[2:]) if vector and m > 1 else out

    def finish(self, on_step):
        """Wait for the forward's actions, step the envs, and yield the episodes that ended."""
        if self.ready is not None:
            self.ready.synchronize()
            self.out, self.ready = self.out.numpy(), None
        for r, slots in enumerate(self.row_slots):
            self.actions[slots] = self.out[r, : len(slots)]
        live = np.array([s for r in self.row_slots for s in r], dtype=np.int64)
        self.obs, rewards, done, used = self.slots.step(self.actions)
        if on_step is not None:
            on_step(self.slots)
        self.ret[live] += rewards[live]
        self.frames[live] += used[live]
        ended = live[done[live]]
        if not len(ended):
            return
        bcs = dict(zip(ended.tolist(), self.slots.behaviors(ended).tolist())) if self.runner.bc_dim else {}
        for row in range(len(self.row_slots) - 1, -1, -1):  # backwards, so moving the last row never skips one
            slots = self.row_slots[row]
            for slot in [s for s in slots if done[s]]:
                bc = bcs.get(slot)
                result = (self.key[slot], float(self.ret[slot]), int(self.frames[slot]), None if bc is None else tuple(bc))
                if self.runner.obs_stats:
                    result += ((self.obs_sum[slot].copy(), self.obs_sq[slot].copy(), int(self.obs_n[slot])),)
                yield result
                slots.remove(slot)
                self.free.append(slot)
            if not slots:
                last = len(self.row_slots) - 1
                if row != last:
                    self._move_row(last, row)
                    self.row_slots[row], self.row_id[row] = self.row_slots[last], self.row_id[last]
                    self.row_several[row] = self.row_several[last]
                self.row_slots.pop()
                self.row_id.pop()
                self.row_several.pop()


class EpisodeRunner:
    """Plays episodes of many genomes at once in `n_slots` environment slots.

    On a GPU (`device` not "cpu") the slots are split into two lanes that take
    turns: while the GPU runs one lane's forward, this process steps the
    other lane's environments, so the GPU never waits on an env step and the
    envs never wait on the GPU (the CPU path is one lane: a forward and an
    env step use the same core). Run one runner per core for many cores.
    Lanes change only the speed: `lanes=2` on the CPU gives the same outcomes.
    """

    def __init__(self, env_spec, arch: Architecture, table: NoiseTable | None, n_slots: int, max_frames: int,
                 device: str = "cpu", obs_norm=None, group: int = 8, lanes: int | None = None,
                 obs_stats: bool = False, min_rows: int = 1):
        self.arch, self.table, self.n_slots, self.device = arch, table, n_slots, device
        self.obs_stats = obs_stats  # results carry a 5th item: (sum, sum of squares, count) of the observations
        self.min_rows = min_rows  # forwards cover at least this many weight rows (padded with the first row)
        lanes = (1 if device == "cpu" else 2) if lanes is None else lanes
        lanes = max(1, min(lanes, n_slots))
        sizes = [n_slots // lanes + (i < n_slots % lanes) for i in range(lanes)]
        self.max_group = max(1, min(group, min(sizes)))  # episodes of one genome per weight row, at most
        self.max_rows = play_rows(arch, device, min(sizes), env_spec,  # individuals in play per lane, at most
                                  cache_dir_of(None if table is None else table.path))
        # A lane never has more episodes in play than its rows times their episodes: it builds no slot it could not
        # fill (with 1 individual in play, 8 of 16: half the emulators, and a step copies half the frame stacks).
        sizes = [min(size, self.max_rows * self.max_group) for size in sizes]
        self.cache = None if table is None else ParentCache(arch, table, capacity=64, threads=1)  # None: weights only
        self.counts = {"forwards": 0, "rows": 0, "observations": 0}  # forward calls, weight rows read, slots played
        self.lanes = [_Lane(self, env_spec, size, max_frames) for size in sizes]
        self.slots = self.lanes[0].slots  # the one lane's slots on the CPU (recording, tests)
        background = self.slots.background  # slots whose frames are a fixed picture but for a few pixels
        if background is not None and device == "cpu" and arch.layers[0].kind == "conv":
            self.policy = BackgroundPolicy(arch, background, device)
            for lane in self.lanes:
                lane.base = torch.zeros(lane.n_slots, self.policy.base_size)
        else:
            self.policy = BatchedPolicy(arch, device)
        self.bc_dim = self.slots.bc_dim  # slots with behaviours define bc_dim and behaviors()
        self.obs_norm = None  # (mean, std) tensors applied to vector observations
        if obs_norm is not None:
            self.obs_norm = tuple(torch.as_tensor(np.asarray(a), dtype=torch.float32, device=device) for a in obs_norm)

    @property
    def matrix(self) -> bool:
        """Whether several episodes of a genome take the matrix kernel here: only where it lets them share a
        forward. Where two rows of one GEMM do not each get their bits alone (MKL's AVX2 path), they take the
        vector kernel too. Checked with two rows (once per thread count: `shared_rows` caches it) whatever
        --group and the slots allow, so speed options never pick a kernel."""
        return self.policy.shared_rows(2) >= 2

    def set_parents(self, parents) -> None:
        """Keep exactly these genomes decoded (the current generation's parents); nothing to keep without a table."""
        if self.cache is not None:
            self.cache.keep_only(parents)

    def input(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations as the network takes them: uint8 images as they are (the policy scales them
        before gathering the first conv's patches, same bits), vectors as float32, normalised and clipped."""
        if obs.dtype == torch.uint8 and self.policy.takes_images:
            return obs.to(self.device)
        x = obs_to_input(obs, self.device)
        if self.obs_norm is not None:
            mean, std = self.obs_norm
            x = torch.clamp((x - mean) / std, -NORM_CLIP, NORM_CLIP)
        return x

    def run(self, episodes, more=None, on_step=None):
        """Play `episodes` (and those `more()` returns when asked) and yield ``(key, return, frames, behavior)``.

        `behavior` is the episode's behaviour characteristic (a tuple of
        floats, e.g. the Hard Maze's final (x, y)) when the slots offer one
        (``slots.bc_dim``), else None. A runner built with `obs_stats` adds a
        fifth item: ``(sum, sum of squares, count)`` of the raw observations
        the episode acted on (float64, summed in step order; `obs_stats`).

        `more` is called whenever slots are free and the local queue is empty;
        it returns a list of further episodes, or an empty list when there are none.
        `on_step(slots)`, if given, is called after every step of a lane's slots (videos).
        Results come in the order episodes end; the outcome of each depends
        only on its genome, its seed and whether it is one of several (`Episode.several`).
        """
        group = self.policy.shared_rows(self.max_group) if self.max_group > 1 else 1  # with the playing threads
        pending = deque(episodes)
        exhausted = more is None
        in_flight = []  # lanes whose forward has been launched, oldest first
        while True:
            for lane in self.lanes:
                if lane in in_flight:
                    continue
                if lane.free and len(lane.row_slots) < self.max_rows and not pending and not exhausted:
                    got = more()
                    pending.extend(got)
                    exhausted = not got
                lane.fill(pending, group)
                if lane.row_slots:
                    lane.launch()
                    in_flight.append(lane)
            if not in_flight:
                if pending or not exhausted:
                    continue
                return
            yield from in_flight.pop(0).finish(on_step)

    def close(self) -> None:
        for lane in self.lanes:
            lane.slots.close()
