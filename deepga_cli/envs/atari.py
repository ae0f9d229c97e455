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
`SnapshotSlots` (ale_slots.py), which restores a snapshot taken once per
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
from functools import cache
from typing import TYPE_CHECKING

import numpy as np

from deepga_cli.errors import DependencyMissingError, EnvError, UnknownNameError

if TYPE_CHECKING:
    from deepga_cli.envs.registry import EnvInfo, EnvSpec

DEFAULT_MAX_FRAMES = 20_000  # the paper's cap of a training / elite-selection episode, in game frames
ALE_SEED_MODULUS = 2**31  # ale-py's reset seeds are C++ ints; only values >= 0 reseed
MIN_ALE_PY = (0, 12)  # partial resets with per-slot seeds; the frame cap counted in frames, not steps


@dataclass(frozen=True)
class AtariProfile:
    """How emulator frames become agent steps and observations (see the module docstring)."""

    frame_skip: int = 4  # emulator frames per agent step; the action repeats, rewards add up
    maxpool: bool = True  # observe the pixel max of a step's last two frames (sprites flicker)
    obs_size: int = 84  # grey frames resized to obs_size x obs_size (OpenCV INTER_AREA)
    stack_frames: int = 4  # frames per observation, oldest first, newest last
    noop_max: int = 30  # reset plays k NOOP frames, k uniform on 0 .. noop_max - 1, from the seed
    fire_reset: bool = False  # ale-py's one FIRE frame after the no-ops (the paper's code used 2 steps)
    sticky_actions: float = 0.0  # repeat_action_probability: the paper used none
    full_action_space: bool = False  # False: the game's minimal action set (Frostbite 18, Pong 6)
    episodic_life: bool = False  # False: losing a life does not end the episode, game over does
    reward_clipping: bool = False  # False: the fitness is the unclipped game score


PROFILES = {"deepga-v1": AtariProfile()}
DEFAULT_PROFILE = "deepga-v1"


def _profile(spec: EnvSpec) -> AtariProfile:
    """The profile `spec` names."""
    try:
        return PROFILES[spec.profile]
    except KeyError:
        raise UnknownNameError(
            f"profile {spec.profile!r} of {spec.id!r} is not an Atari profile; choose one of {list(PROFILES)}"
        ) from None


def _ale():
    """The ale_py module (>= 0.12), or a DependencyMissingError naming the package."""
    try:
        import ale_py
        import ale_py.vector_env  # noqa: F401  (the C++ vector env)
    except ImportError as e:
        raise DependencyMissingError(
            f"Atari envs need ale-py >= 0.12 (import failed: {e}); install it with `pip install 'ale-py>=0.12,<0.13'`"
        ) from None
    version = tuple(int(part) for part in ale_py.__version__.split("+")[0].split(".")[:2])
    if version < MIN_ALE_PY:
        raise DependencyMissingError(
            f"Atari envs need ale-py >= 0.12 (its vector env's partial seeded resets), found {ale_py.__version__};"
            " upgrade with `pip install 'ale-py>=0.12,<0.13'`"
        )
    return ale_py


def _rom_path(game: str, env_id: str) -> str:
    """Path of ROM `game` (of env `env_id`), checked by ale-py."""
    ale_py = _ale()
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ale-py warns before returning None for an unknown ROM
        path = ale_py.roms.get_rom_path(game)
    if path is None:
        raise EnvError(f"env {env_id!r}: ale-py {ale_py.__version__} ships no ROM {game!r}; see `deepga envs`")
    return str(path)


@cache
def _action_names(game: str, full_action_space: bool) -> tuple[str, ...]:
    """Names of the game's action set (loads the ROM once, ~0.2 s)."""
    ale_py = _ale()
    ale_py.ALEInterface.setLoggerMode(ale_py.LoggerMode.Error)
    ale = ale_py.ALEInterface()
    ale.loadROM(_rom_path(game, game))
    actions = ale.getLegalActionSet() if full_action_space else ale.getMinimalActionSet()
    return tuple(a.name for a in actions)


def env_info(spec: EnvSpec) -> EnvInfo:
    """Observation shape and action set of an Atari `spec`."""
    from deepga_cli.envs.registry import EnvInfo

    p = _profile(spec)
    names = _action_names(spec.game, p.full_action_space)
    return EnvInfo((p.obs_size, p.obs_size, p.stack_frames), "uint8", len(names), "argmax", names)


def _check_int(what: str, value, low: int, high: int) -> int:
    """`value` as an int in [low, high], or an EnvError saying so."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise EnvError(f"{what} must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


def check_reset_args(slots, seeds, n_slots: int, seed_limit: int = 2**32) -> tuple[np.ndarray, np.ndarray]:  # limit: a power of 2
    """`reset_slots` arguments as flat arrays, or an EnvError naming the rule broken."""
    slots = np.asarray(slots).reshape(-1)
    seeds = np.asarray(seeds).reshape(-1)
    if slots.size == 0:
        return slots, seeds
    if slots.shape != seeds.shape:
        raise EnvError(f"reset_slots needs one seed per slot, got {slots.size} slots and {seeds.size} seeds")
    if slots.dtype.kind not in "iu" or slots.min() < 0 or slots.max() >= n_slots:
        raise EnvError(f"slot indices must be integers in [0, {n_slots - 1}], got {slots.tolist()}")
    if np.unique(slots).size != slots.size:
        raise EnvError(f"slot indices must be distinct, got {slots.tolist()}")
    if seeds.dtype.kind not in "iu" or seeds.min() < 0 or int(seeds.max()) >= seed_limit:
        raise EnvError(f"episode seeds must be integers in [0, 2**{seed_limit.bit_length() - 1}), got {seeds.tolist()}")
    return slots, seeds


def check_actions(actions, n_slots: int, n_actions: int, env_id: str) -> np.ndarray:
    """`step`'s actions as an array, or an EnvError (ale-py deadlocks on an out-of-range action)."""
    actions = np.asarray(actions)
    if actions.shape != (n_slots,) or actions.dtype.kind not in "iu":
        raise EnvError(
            f"step needs an integer action per slot, shape ({n_slots},); got dtype {actions.dtype} shape {actions.shape}"
        )
    if actions.min() < 0 or actions.max() >= n_actions:
        raise EnvError(f"actions of {env_id!r} must be in [0, {n_actions - 1}], got {actions.tolist()}")
    return actions


class UintSlots:
    """What every deepga-v1 slot kind shares: its observation layout and live-slot mask."""

    profile: AtariProfile
    _active: np.ndarray

    @property
    def obs_shape(self) -> tuple[int, int, int]:
        """Shape of one slot's observation: (84, 84, 4), channel 3 the newest frame."""
        return (self.profile.obs_size, self.profile.obs_size, self.profile.stack_frames)

    @property
    def obs_dtype(self):
        """numpy dtype of observations (uint8; the policy scales to [0, 1])."""
        return np.dtype(np.uint8)

    @property
    def active(self) -> np.ndarray:
        """Boolean mask of the slots with an episode in progress (a copy)."""
        return self._active.copy()


class AtariSlots(UintSlots):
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
        self.spec = spec
        self.profile = p = _profile(spec)
        self.n_slots = _check_int("n_slots", n_slots, 1, 4096)
        self.max_frames = _check_int("max_frames", max_frames, 1, 2**31 - 1)
        num_threads = _check_int("num_threads", num_threads, 1, 1024)
        _rom_path(spec.game, spec.id)  # a clear error for an unknown ROM before ale-py asserts
        ale_py = _ale()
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
        if self._env is None:
            raise EnvError(f"AtariSlots of {self.spec.id!r} is closed; make a new one")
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

    def close(self) -> None:
        """Stop the emulator threads; the slots cannot be used afterwards."""
        if self._env is not None:
            self._env.close()
            self._env = None  # dropping ale-py's vector interface joins its threads

    def __enter__(self) -> AtariSlots:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _nhwc(obs: np.ndarray) -> np.ndarray:
    """ale-py's (n, stack, H, W) seen as (n, H, W, stack): a view, since a transposing copy costs ~5 ms a step."""
    return obs.transpose(0, 2, 3, 1)  # ale-py returns a fresh array per call, so the view stays valid


def make_slots(spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1):
    """The family hook `deepga_cli.envs.make_slots` calls for Atari specs.

    "deepga-v1" gets `SnapshotSlots` (deepga_cli/envs/ale_slots.py): the same
    bytes as `AtariSlots` (tests/test_envs_snapshot.py), without the ROM reload
    per episode. Without OpenCV (it resizes the frames there) it falls back to
    `AtariSlots`: slower, same trajectories.
    """
    from deepga_cli.envs import ale_slots  # imports this module: imported here, not at the top

    if spec.profile == "deepga-v1" and ale_slots.available():
        return ale_slots.SnapshotSlots(spec, n_slots, max_frames, num_threads)
    return AtariSlots(spec, n_slots, max_frames, num_threads)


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
