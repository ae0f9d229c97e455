"""Atari episode slots with the paper's DQN preprocessing (Such et al. 2018, Sec. 4.1 and SI "frames").

`AtariSlots` runs `n_slots` episodes side by side on ale-py's C++ vector env
(`ale_py.vector_env.AtariVectorEnv`, ale-py 0.12.1) so that an evaluator can
refill a slot with the next episode the moment one ends. `play_episode` plays
one episode alone through a one-slot instance: the reference the tests
compare against, and the naive baseline: `make_slots` gives the evaluator the
faster, bit-identical `SnapshotSlots` instead (see "Reset" below).

Profile "deepga-v1", what one agent step is:
  - the action (an index into the game's MINIMAL action set) is repeated for
    4 emulator frames, rewards summed, UNCLIPPED; the step stops early at
    game over or at the frame cap;
  - observation: the pixel max of the last two of those frames, ALE's grey
    palette, resized to 84x84 (OpenCV INTER_AREA), the last 4 such frames
    stacked. Layout: uint8, shape (84, 84, 4) per slot (NHWC for a batch);
    channel 3 is the newest frame, channel 0 the oldest. After a reset the
    stack is three zero frames and the first frame;
  - no sticky actions (repeat_action_probability 0), no FIRE at reset, one
    episode is the whole game across all lives (game over ends it).

Reset, seeds, the key invariant. `reset_slots(slots, seeds)` starts a new
episode in just those slots through ale-py's partial reset
(``reset(seed=..., options={"reset_mask": ...})``). A seeded reset RELOADS the
ROM (setInt("random_seed"), reseed the no-op generator, loadROM), then plays
k NOOP frames, k uniform on 0..29 drawn by ale-py from std::mt19937(seed).
So an episode's trajectory (observations, rewards, frames, length) depends
only on its seed and its actions: never on its slot, on the other slots or on
what the slot played before. Verified (tests/test_envs_atari.py): masked-out
slots are left untouched, and an episode replays bit for bit in any slot at
any time. Seeds are uint32; ale-py takes a non-negative int32 (a negative one
silently means "do not reseed"), so the seed handed over is ``seed % 2**31``.
The reload costs ~0.2-0.3 s of CPU per episode (ale-py rebuilds its phosphor
palette in loadROM), about 1,000 game frames of emulation; an unseeded reset
is cheaper but draws its no-ops from the slot's own history, which would
break the invariant, so every episode is seeded here. That is why
`make_slots` does not build this class for "deepga-v1": it builds
`SnapshotSlots` (snapshot.py), which restores a snapshot taken once per
no-op count instead (~0.5 ms a reset) and gives the same bytes step by
step (tests/test_envs_snapshot.py). `AtariSlots` stays as the reference the
tests compare against and behind `play_episode`. The paper's code played 1 to
30 no-ops and then FIRE for two agent steps; ale-py offers 0 to 29 and a
one-frame FIRE, and this profile takes the no-ops without the FIRE.

Frames (docs/design.md, invariant 6). An episode's game frames are every emulator
frame it consumed: its reset no-ops plus every frame of every step, frame
skip included (the start-up frames ALE emulates inside `reset_game` are not
counted; ALE's own counter leaves them out too). `step` reports per slot the frames since the
previous report, read from ALE's episode frame counter: usually 4, fewer on
the step that ends the episode, and on the FIRST step of an episode also its
reset no-ops. Summing `frames` over an episode's steps gives its total. The
cap `max_frames` counts frames after the reset only (no-ops excluded), so an
episode has at most max_frames + 29 frames.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from deepga_cli.envs.atari.ale import ALE_SEED_MODULUS, ProfileSlots, load_ale, profile_of, rom_path
from deepga_cli.envs.base import EnvSpec, check_actions, check_int, check_reset_args
from deepga_cli.envs.registry import FAMILIES
from deepga_cli.errors import EnvError

DEFAULT_MAX_FRAMES = FAMILIES["atari"].max_frames  # 20,000: the paper's training cap, in game frames


class AtariSlots(ProfileSlots):
    """`n_slots` Atari episodes stepped together; any slot can start a new episode at any time.

    Args:
        spec: an Atari `EnvSpec` (from `resolve_env`).
        n_slots: number of episodes played side by side.
        max_frames: episode cap in game frames after the reset (20,000 in
            training, 400,000 in the paper's final test).
        num_threads: C++ worker threads stepping the slots (at most the cores).

    No slot has an episode until `reset_slots` gives it one. A slot whose
    episode has ended (or never started) is idle: it is still stepped, with
    whatever action the caller passes, and reports reward 0, frames 0 and
    done False, until `reset_slots` starts its next episode.

    Example:
        >>> slots = AtariSlots(resolve_env("Frostbite"), 2, max_frames=400)
        >>> obs = slots.reset_slots(np.array([0, 1]), np.array([7, 8]))  # (2, 84, 84, 4) uint8
        >>> obs, rewards, done, frames = slots.step(np.zeros(2, np.int64))
    """

    def __init__(self, spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1):
        if spec.family != "atari":
            raise EnvError(f"AtariSlots plays Atari envs; {spec.id!r} is of family {spec.family!r}")
        self.spec, self.env_id = spec, spec.id
        self.profile = p = profile_of(spec)
        self.n_slots = check_int("n_slots", n_slots, 1, 4096)
        self.max_frames = check_int("max_frames", max_frames, 1, 2**31 - 1)
        num_threads = check_int("num_threads", num_threads, 1, 1024)
        rom_path(spec.game, spec.id)  # a clear error for an unknown ROM before ale-py asserts
        ale_py = load_ale()
        self._env = ale_py.vector_env.AtariVectorEnv(
            spec.game, self.n_slots, num_threads=num_threads,
            max_num_frames_per_episode=self.max_frames,  # frames after the reset (ale-py 0.12; once steps)
            repeat_action_probability=p.sticky_actions, full_action_space=p.full_action_space,
            img_height=p.obs_size, img_width=p.obs_size, grayscale=True, stack_num=p.stack_frames,
            frameskip=p.frame_skip, maxpool=p.maxpool, noop_max=p.noop_max, episodic_life=p.episodic_life,
            life_loss_info=False, reward_clipping=p.reward_clipping, use_fire_reset=p.fire_reset,
            autoreset_mode="NextStep",  # an ended slot is reset on its next step unless we reset it first
        )
        self.n_actions = int(self._env.single_action_space.n)
        self._env.reset()  # ale-py refuses to step before one full reset; no slot is active yet
        self._active = np.zeros(self.n_slots, dtype=bool)  # slot has an episode in progress
        self._reported = np.zeros(self.n_slots, dtype=np.int64)  # ALE episode frame counter at last report
        self.noop_frames = np.zeros(self.n_slots, dtype=np.int64)  # no-op frames of each slot's latest reset

    def _vec(self):
        """The live vector env, or an EnvError once closed."""
        self._check_open()
        return self._env

    def reset_slots(self, slots, seeds) -> np.ndarray:
        """Start a new episode in each of `slots` with the matching seed; other slots are untouched.

        Args:
            slots: distinct slot indices, any order.
            seeds: one integer seed in [0, 2**32) per slot (the episode's
                identity: it fixes the no-op count; ``seed % 2**31`` reaches ale-py).

        Returns:
            uint8 array (len(slots), 84, 84, 4): each new episode's first
            observation, in the order of `slots`.
        """
        env = self._vec()
        slots, seeds = check_reset_args(slots, seeds, self.n_slots)
        if slots.size == 0:
            return np.zeros((0,) + self.obs_shape, dtype=np.uint8)
        order = np.argsort(slots)  # ale-py pairs seeds with the masked slots in ascending slot order
        mask = np.zeros(self.n_slots, dtype=bool)
        mask[slots] = True
        ale_seeds = (seeds[order].astype(np.uint64) % ALE_SEED_MODULUS).astype(np.int64)
        obs, info = env.reset(seed=ale_seeds, options={"reset_mask": mask})
        self.noop_frames[slots] = info["episode_frame_number"][slots]
        self._reported[slots] = 0  # so the first step reports the no-op frames too
        self._active[slots] = True
        return _nhwc(obs[slots])

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One agent step in every slot.

        Args:
            actions: integer array (n_slots,), indices into the minimal action
                set; idle slots' entries are played but their results ignored.

        Returns:
            ``(obs, rewards, done, frames)``: obs uint8 (n_slots, 84, 84, 4), a
            transposed view of a fresh array (not C-contiguous; torch takes it as is);
            rewards float64, unclipped; done bool, True on the step that ends a
            slot's episode (game over or cap), after which the slot is idle;
            frames int64, game frames since the previous report (the first step
            of an episode includes its reset no-ops). Idle slots: 0, False, 0.
        """
        env = self._vec()
        actions = check_actions(actions, self.n_slots, self.n_actions, self.spec.id)
        obs, rewards, terminated, truncated, info = env.step(actions.astype(np.int64, copy=False))
        active = self._active
        counter = info["episode_frame_number"].astype(np.int64)
        frames = np.where(active, counter - self._reported, 0)
        rewards = np.where(active, rewards, 0).astype(np.float64)
        done = (terminated | truncated) & active
        self._reported = counter
        self._active = active & ~done
        return _nhwc(obs), rewards, done, frames

    def _release(self) -> None:
        """Stop the emulator threads."""
        self._env.close()
        self._env = None  # dropping ale-py's vector interface joins its threads


def _nhwc(obs: np.ndarray) -> np.ndarray:
    """ale-py's (n, stack, H, W) seen as (n, H, W, stack): a view, since a transposing copy costs ~5 ms a step."""
    return obs.transpose(0, 2, 3, 1)  # ale-py returns a fresh array per call, so the view stays valid


@dataclass(frozen=True)
class EpisodeRecord:
    """One episode step by step, as `play_episode` saw it."""

    seed: int  # the episode seed
    actions: np.ndarray  # (steps,) int64, the action of each step
    rewards: np.ndarray  # (steps,) float64, unclipped reward of each step
    frames: np.ndarray  # (steps,) int64, game frames of each step; frames[0] includes the no-ops
    noop_frames: int  # NOOP frames played at reset (0..29), already counted in frames[0]
    observations: np.ndarray | None  # (steps + 1, 84, 84, 4) uint8 if kept: reset obs, then one per step

    @property
    def total_reward(self) -> float:
        """The episode's score: the fitness."""
        return float(self.rewards.sum())

    @property
    def total_frames(self) -> int:
        """All game frames the episode consumed, reset no-ops included."""
        return int(self.frames.sum())


def play_episode(spec: EnvSpec, seed: int, policy: Callable[[np.ndarray], int],
                 max_frames: int = DEFAULT_MAX_FRAMES, keep_obs: bool = False) -> EpisodeRecord:
    """Play one episode alone (a one-slot `AtariSlots`): the reference path and the naive baseline.

    Args:
        spec: an Atari `EnvSpec`.
        seed: the episode seed, in [0, 2**32).
        policy: maps one observation, uint8 (84, 84, 4), to an action index.
        max_frames: cap in game frames after the reset.
        keep_obs: also return every observation (memory: 28 KB per step).

    Returns:
        The `EpisodeRecord`.
    """
    actions, rewards, frames, kept = [], [], [], []
    with AtariSlots(spec, 1, max_frames) as slots:
        obs = slots.reset_slots(np.array([0]), np.array([seed]))[0]
        noops = int(slots.noop_frames[0])
        while True:
            if keep_obs:
                kept.append(obs)
            action = int(policy(obs))
            batch, reward, done, used = slots.step(np.array([action], dtype=np.int64))
            obs = batch[0]
            actions.append(action)
            rewards.append(reward[0])
            frames.append(used[0])
            if done[0]:
                break
    if keep_obs:
        kept.append(obs)
    return EpisodeRecord(
        int(seed), np.array(actions, dtype=np.int64), np.array(rewards, dtype=np.float64),
        np.array(frames, dtype=np.int64), noops, np.stack(kept) if keep_obs else None,
    )
