"""What every environment family shares: the spec and info types, the slot interface and its argument checks.

An evaluator plays many episodes side by side in *slots* (Such et al. 2018,
Sec. 3: each worker plays episodes, the master only sees scores). `Slots` is
the interface every family implements (Atari's C++ vector env and snapshot
slots, the paper-2018 pipeline, the Hard Maze, any Gymnasium env):
``reset_slots(slots, seeds)`` starts episodes in some slots, ``step(actions)``
steps all of them, ``active`` says which have an episode in progress. The
parts that are the same everywhere (the live-slot mask, closing, the context
manager, "no behaviour", "no background", "cannot render") are written once
here; the checks of the arguments are the functions below.

This module imports nothing of deepga but its errors: it is the leaf of `envs`.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from deepga_cli.errors import EnvError


@dataclass(frozen=True)
class EnvSpec:
    """One environment as deepga plays it: what it is and how its observations are made."""

    id: str  # canonical id, e.g. "ALE/Frostbite", "deepga/HardMaze-v0", "Humanoid-v5", "mymod:MyEnv-v0"; files record it
    family: str  # "atari", "maze", "mujoco" or "gymnasium": the registry entry whose module builds its slots
    game: str  # the family's own key: ale-py's ROM id for Atari ("frostbite"), the Gymnasium id otherwise
    profile: str = "deepga-v1"  # preprocessing profile name (each family's default is on its registry entry)

    @property
    def name(self) -> str:
        """The short name, e.g. "Frostbite", "HardMaze", "Humanoid-v5"."""
        name = self.id.split("/", 1)[-1]
        if self.family in ("atari", "maze"):
            base, sep, version = name.rpartition("-v")
            return base if sep and version.isdigit() else name
        return name


@dataclass(frozen=True)
class EnvInfo:
    """What a policy must know about an environment to be built for it."""

    obs_shape: tuple[int, ...]  # one observation; Atari: (84, 84, 4) HWC, channel 3 the newest frame
    obs_dtype: str  # "uint8" for images (the policy scales them to [0, 1]), else "float32"
    n_outputs: int  # network outputs: the size of the action set for "argmax" policies
    output: str  # "argmax" (discrete actions) or "continuous"
    action_names: tuple[str, ...] = ()  # discrete actions by name, e.g. ("NOOP", "FIRE", ...)
    bc_dim: int = 0  # length of an episode's behaviour characteristic (Hard Maze: final (x, y)); 0: none

    @property
    def observes_images(self) -> bool:
        """Whether observations are HxWxC images (a conv net's input) rather than vectors."""
        return len(self.obs_shape) == 3


def check_int(what: str, value, low: int, high: int) -> int:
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
    """`step`'s discrete actions as an array, or an EnvError (ale-py deadlocks on an out-of-range action)."""
    actions = np.asarray(actions)
    if actions.shape != (n_slots,) or actions.dtype.kind not in "iu":
        raise EnvError(
            f"step needs an integer action per slot, shape ({n_slots},); got dtype {actions.dtype} shape {actions.shape}"
        )
    if actions.min() < 0 or actions.max() >= n_actions:
        raise EnvError(f"actions of {env_id!r} must be in [0, {n_actions - 1}], got {actions.tolist()}")
    return actions


def check_continuous_actions(actions, n_slots: int, act_dim: int, env_id: str, live: np.ndarray) -> np.ndarray:
    """`step`'s actions as a float array (n_slots, act_dim), finite in the `live` rows, or an EnvError saying why."""
    actions = np.asarray(actions)
    if actions.shape != (n_slots, act_dim) or actions.dtype.kind != "f":
        raise EnvError(
            f"step of {env_id!r} needs float actions of shape ({n_slots}, {act_dim}), one row per slot;"
            f" got dtype {actions.dtype} shape {actions.shape}"
        )
    finite = np.isfinite(actions[live]).all(axis=1)
    if not finite.all():
        raise EnvError(
            f"actions of {env_id!r} must be finite; slots {live[~finite].tolist()} have NaN or infinite outputs"
        )
    return actions


class Slots(abc.ABC):
    """`n_slots` episodes stepped together; any slot can start a new episode at any time.

    No slot has an episode until `reset_slots` gives it one. A slot whose
    episode has ended (or never started) is idle: it reports reward 0,
    frames 0 and done False until `reset_slots` starts its next episode. An
    episode's trajectory depends only on its seed and its actions, never on
    its slot or on what the slot played before (each family's tests check it).

    A family sets `env_id`, `n_slots`, `n_actions` (discrete actions, or continuous
    outputs per step), `max_frames` and the `_active` mask in its constructor.
    """

    env_id: str  # the id error messages name
    n_slots: int
    n_actions: int
    max_frames: int
    bc_dim: int = 0  # length of `behaviors()` rows; 0: episodes have no behaviour characteristic
    background = None  # uint8 image every observation equals but for `foreground(slots)`; None: no such picture
    metadata: dict = {}  # Gymnasium-style; "render_fps": the real-time rate of `render` frames
    renders: bool = False  # whether `render(slot)` draws the slot's screen (videos)
    _active: np.ndarray
    _closed: bool = False

    @property
    @abc.abstractmethod
    def obs_shape(self) -> tuple[int, ...]:
        """Shape of one slot's observation, e.g. (84, 84, 4) or (348,)."""

    @property
    @abc.abstractmethod
    def obs_dtype(self) -> np.dtype:
        """numpy dtype of observations: uint8 images or float32."""

    @abc.abstractmethod
    def reset_slots(self, slots, seeds) -> np.ndarray:
        """Start a new episode in each of `slots` with the matching seed; return their first observations."""

    @abc.abstractmethod
    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One step in every slot: ``(obs, rewards float64, done bool, frames int64)``, idle slots 0, False, 0."""

    @property
    def active(self) -> np.ndarray:
        """Boolean mask of the slots with an episode in progress (a copy)."""
        return self._active.copy()

    def behaviors(self, slots) -> np.ndarray:
        """float64 (len(slots), bc_dim): each slot's behaviour characteristic; only where `bc_dim` > 0."""
        raise EnvError(f"{type(self).__name__} episodes have no behaviour characteristic (bc_dim 0)")

    def foreground(self, slots):
        """Rectangles (i, top, left, bottom, right) outside which observation slots[i] equals `background`."""
        raise EnvError(f"{type(self).__name__} observations are not a fixed picture: they have no foreground")

    def render(self, slot: int) -> np.ndarray:
        """uint8 (H, W, 3): slot `slot`'s screen, for videos; only where `renders`."""
        raise EnvError(f"{type(self).__name__} cannot render its slots")

    def _check_open(self) -> None:
        """An EnvError once closed."""
        if self._closed:
            raise EnvError(f"{type(self).__name__} of {self.env_id!r} is closed; make a new one")

    def _release(self) -> None:
        """Free what the slots hold (threads, emulators); `close` calls it once."""

    def close(self) -> None:
        """Free the slots' resources; they cannot be used afterwards."""
        if not self._closed:
            self._release()
            self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
