"""Gymnasium episode slots: MuJoCo (Such et al. 2018, SI "Humanoid Locomotion") and any other Gymnasium env.

The paper evolved a 2 x 256 tanh MLP for OpenAI Gym's Humanoid-v1: 376
numbers in, 17 joint torques out. Gym's v1 needed mujoco-py and is gone;
Gymnasium's Humanoid-v4 observes the same 376-number layout and Humanoid-v5
(the default, "Humanoid") 348: v5 drops 28 numbers that are always zero (the
world body's inertia, velocity and contact forces, the free joint's actuator
forces). Every other registered Gymnasium id plays the same way (`lookup`),
and so does a user's own env named ``module:Id``, Gymnasium's convention: the
module is imported (which registers Id) and ``gymnasium.make("module:Id")``
builds it; the canonical id keeps the module, so a genome names it and
`deepga eval` works in a fresh process.

Names. `MUJOCO_IDS` maps every id whose entry point is one of Gymnasium's
MuJoCo envs ("Humanoid-v5", "Humanoid-v4", "Hopper-v5", ...) to itself;
`MUJOCO_ALIASES` maps each unversioned base name to its newest version
("Humanoid" -> "Humanoid-v5"). The version is part of the name here, unlike
Atari's: v4 and v5 observe different vectors. Building the tables reads
Gymnasium's registry only; no env is built at import.

Spaces, profile "deepga-v1", what one step is:
  - actions: a 1-D Box takes the network's raw outputs, clipped to
    [low, high] (Humanoid: [-0.4, 0.4]) before the env sees them (the paper's
    code handed them to Gym unclipped and MuJoCo clamped the controls inside
    the simulation: the same motion); a Discrete(n) space takes the argmax of
    n outputs (plus the space's `start`);
  - observations: a 1-D Box (or MultiBinary) as a float32 vector, a Discrete
    one one-hot, a uint8 Box of shape (H, W, C) or (H, W) as an image
    (H, W, C) for the conv nets. No normalisation here: the engine's input
    normalisation (deepga_cli/engine/obs_stats.py) is the policy's business;
    Dict, Tuple, MultiDiscrete, Text and other spaces are refused in one line;
  - reward: the env's reward as is (float64), summed over the episode;
  - a "frame" is one env step. `step` reports 1 frame per step of a live slot.

Episode end. Each slot holds ``gymnasium.make(id, disable_env_checker=True)
.unwrapped`` and steps it directly: Gymnasium's wrappers (TimeLimit,
OrderEnforcing; the checker is off) cost ~2-5% of a Humanoid step here, and
the cap must be counted by the slot anyway, since a slot is refilled
mid-run. An episode ends when the env terminates, when it truncates, or after
``min(max_frames, the id's registered max_episode_steps)`` steps: the
paper's code took ``min(timestep_limit, env_timestep_limit)`` in the same
way, so Humanoid stops at 1,000 steps and CartPole-v1 at 500 whatever is asked.

Reset, seeds, the key invariant. `reset_slots(slots, seeds)` calls
``env.reset(seed=int(seed))`` in each named slot: Gymnasium reseeds the env's
generator (MuJoCo's `mj_resetData` also clears the whole simulation state).
So an episode's trajectory depends only on its seed and its actions, never on
the slot or on what ran before in it, for every env that follows Gymnasium's
reset contract; it equals what a plain ``gymnasium.make(id)`` env gives for
that seed and those actions (tests/test_envs_gym.py checks both).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from types import MappingProxyType

import numpy as np

from deepga_cli.envs.base import (
    EnvInfo, EnvSpec, Slots, check_actions, check_continuous_actions, check_int, check_reset_args,
)
from deepga_cli.envs.registry import FAMILIES
from deepga_cli.errors import DependencyMissingError, EnvError, UnknownNameError

PROFILES = FAMILIES["gymnasium"].profiles  # ("deepga-v1",), the mujoco family's too
DEFAULT_MAX_FRAMES = FAMILIES["gymnasium"].max_frames  # env steps, when a caller gives no cap
MUJOCO_ENTRY_POINT = "gymnasium.envs.mujoco."  # entry points of Gymnasium's own MuJoCo envs start so
INSTALL_HINT = "install them with `pip install mujoco 'gymnasium[mujoco]'` (the extra brings imageio, which it imports)"
SUPPORTED = ("observations: a 1-D Box or MultiBinary (a vector), a uint8 Box (H, W[, C]) (an image), Discrete (one-hot);"
             " actions: Discrete (the argmax of the outputs) or a 1-D float Box (the outputs, clipped)")


def _gymnasium():
    """The gymnasium module, or a DependencyMissingError naming the package."""
    try:
        import gymnasium
    except ImportError as e:
        raise DependencyMissingError(
            f"MuJoCo and other Gymnasium envs need gymnasium (import failed: {e});"
            " install it with `pip install gymnasium`"
        ) from None
    return gymnasium


def _version(env_id: str) -> tuple[str, int]:
    """("Humanoid", 5) for "Humanoid-v5"; version -1 if the id has none."""
    base, sep, v = env_id.rpartition("-v")
    return (base, int(v)) if sep and v.isdigit() else (env_id, -1)


def _mujoco_ids() -> tuple[str, ...]:
    """Every registered id whose entry point is one of Gymnasium's MuJoCo envs, sorted."""
    try:
        registry = _gymnasium().registry
    except DependencyMissingError:
        return ()
    return tuple(sorted(
        env_id for env_id, spec in registry.items()
        if isinstance(spec.entry_point, str) and spec.entry_point.startswith(MUJOCO_ENTRY_POINT)
    ))  # the v2/v3 ids, mujoco-py's, have a function that raises as their entry point: left out


def _newest(ids) -> Mapping[str, str]:
    """Base name -> its newest versioned id: "Humanoid" -> "Humanoid-v5"."""
    newest: dict[str, tuple[int, str]] = {}
    for env_id in ids:
        base, v = _version(env_id)
        if v > newest.get(base, (-2, ""))[0]:
            newest[base] = (v, env_id)
    return MappingProxyType({base: env_id for base, (_, env_id) in sorted(newest.items())})


MUJOCO_IDS: Mapping[str, str] = MappingProxyType({i: i for i in _mujoco_ids()})  # "Humanoid-v4" -> "Humanoid-v4", ...
MUJOCO_ALIASES: Mapping[str, str] = _newest(MUJOCO_IDS)  # unversioned base name -> newest id: "Humanoid" -> "Humanoid-v5"
_BY_LOWER = {name.lower(): env_id for name, env_id in (*MUJOCO_IDS.items(), *MUJOCO_ALIASES.items())}


def _import_module(module: str, typed: str) -> None:
    """Import the module of a ``module:Id`` name (it registers Id), or an UnknownNameError saying why not."""
    try:
        importlib.import_module(module)
    except ImportError as e:
        raise UnknownNameError(
            f"env {typed!r}: module {module!r} cannot be imported ({e}); name an importable module that registers"
            " the env with gymnasium.register, as module:Id"
        ) from None


def _registered(name: str, registry) -> str | None:
    """The registered id `name` means: exact, differing only in case, or an unversioned name's newest version.

    ale-py's ids (registered once ale_py is imported) are left to the Atari family, which plays them with
    deepga's own preprocessing, so the answer never depends on what was imported before.
    """
    registry = {k: v for k, v in registry.items() if not str(v.entry_point).startswith("ale_py")}
    if name in registry:
        return name
    by_lower = {k.lower(): k for k in registry}
    if name.lower() in by_lower:
        return by_lower[name.lower()]
    newest = {base.lower(): env_id for base, env_id in _newest(registry).items()}
    return newest.get(name.lower())


def lookup(name: str) -> str | None:
    """The Gymnasium id a user named, or None if Gymnasium registers no such id.

    An id outside `MUJOCO_IDS` is built once (cached) to read its spaces.

    Args:
        name: a MuJoCo id ("Humanoid-v4") or alias ("Humanoid"); any other
            registered Gymnasium id ("CartPole-v1", "cartpole": the newest
            version); or ``module:Id``, whose module is imported first (it
            registers Id), Gymnasium's own convention.

    Returns:
        The canonical id, e.g. "Humanoid-v5" for "humanoid", "mymod:MyEnv-v0" for "mymod:myenv-v0".

    Raises:
        EnvError: the id is registered but cannot be played here (its spaces,
            or one of Gymnasium's mujoco-py ids, v2 and v3).
        UnknownNameError: the module of ``module:Id`` cannot be imported, or
            does not register Id.
        DependencyMissingError: building it needs a package that is missing.
    """
    typed = str(name).strip()
    hit = _BY_LOWER.get(typed.lower())
    if hit is not None:
        return hit
    registry = _gymnasium().registry
    module, colon, env_name = typed.rpartition(":")
    if colon:
        _import_module(module, typed)
        env_id = _registered(env_name, registry)
        if env_id is None:
            raise UnknownNameError(
                f"env {typed!r}: importing {module!r} registered no Gymnasium id {env_name!r};"
                f" register it there with gymnasium.register(id={env_name!r}, entry_point=...)"
            )
    else:
        env_id = _registered(typed, registry)
        if env_id is None:
            return None
    if getattr(registry[env_id].entry_point, "__name__", "") == "_raise_mujoco_py_error":  # Gymnasium's v2/v3 stubs
        base, _ = _version(env_id)
        instead = f"; use {MUJOCO_ALIASES[base]!r}" if base in MUJOCO_ALIASES else ""
        raise EnvError(f"env {env_id!r} needs mujoco-py, which Gymnasium no longer runs{instead}")
    canonical = f"{module}:{env_id}" if colon else env_id
    _facts(canonical)  # raises EnvError unless deepga can play both spaces
    return canonical


def _build(env_id: str):
    """``gymnasium.make(env_id, disable_env_checker=True)``, with missing packages turned into one clear error."""
    import warnings

    gymnasium = _gymnasium()
    try:
        with warnings.catch_warnings():  # "Humanoid-v4 is out of date", once per slot: v4 is asked for on purpose
            warnings.simplefilter("ignore", DeprecationWarning)
            return gymnasium.make(env_id, disable_env_checker=True)
    except (ImportError, gymnasium.error.DependencyNotInstalled) as e:
        if env_id in MUJOCO_IDS:
            raise DependencyMissingError(f"MuJoCo env {env_id!r} cannot be built ({e}); {INSTALL_HINT}") from None
        raise DependencyMissingError(
            f"Gymnasium env {env_id!r} needs a package that is not installed ({e}); install what Gymnasium names"
        ) from None
    except gymnasium.error.Error as e:
        raise EnvError(f"env {env_id!r} cannot be built: {e}") from None


@dataclass(frozen=True)
class _Facts:
    """What one env id's spaces and time limit are (read once per id)."""

    obs_kind: str  # "vector", "image" or "one-hot"
    obs_shape: tuple[int, ...]  # as the network sees it: (D,) or (H, W, C)
    discrete: bool  # Discrete actions: the argmax of the outputs
    n_outputs: int  # network outputs per step: the action count, or the Box's size
    low: np.ndarray  # float32 (n_outputs,), a Box's bounds; empty for Discrete
    high: np.ndarray
    start: int  # a Discrete space's first action
    obs_start: int  # a Discrete observation space's first value
    max_episode_steps: int | None  # the registered TimeLimit, None if it has none
    render_fps: float | None  # the env's metadata["render_fps"]


def _one_line(space) -> str:
    return " ".join(str(space).split())


def _observation(env_id: str, space) -> tuple[str, tuple[int, ...], int]:
    """(kind, shape, start) of an observation space deepga plays, or an EnvError naming it and what is played."""
    from gymnasium import spaces

    if isinstance(space, spaces.Box):
        if len(space.shape) == 1 and space.dtype != np.uint8:
            return "vector", tuple(space.shape), 0
        if len(space.shape) in (2, 3) and space.dtype == np.uint8:
            h, w = space.shape[:2]
            return "image", (h, w, space.shape[2] if len(space.shape) == 3 else 1), 0
    elif isinstance(space, spaces.MultiBinary) and len(space.shape) == 1:
        return "vector", tuple(space.shape), 0
    elif isinstance(space, spaces.Discrete):
        return "one-hot", (int(space.n),), int(space.start)
    raise EnvError(
        f"env {env_id!r} has observation space {_one_line(space)}, which deepga does not play; it plays {SUPPORTED};"
        " flatten or select the observation with a Gymnasium wrapper and register the wrapped env"
    )


@cache
def _facts(env_id: str) -> _Facts:
    """Build `env_id` once, check its spaces and read them; EnvError unless deepga plays both."""
    from gymnasium import spaces

    env = _build(env_id)
    try:
        act, obs = env.action_space, env.observation_space
        kind, shape, obs_start = _observation(env_id, obs)
        if isinstance(act, spaces.Discrete):
            n, start = int(act.n), int(act.start)
            low = high = np.zeros(0, np.float32)
        elif isinstance(act, spaces.Box) and len(act.shape) == 1 and np.issubdtype(act.dtype, np.floating):
            n, start = int(act.shape[0]), 0
            low, high = act.low.astype(np.float32), act.high.astype(np.float32)
        else:
            raise EnvError(
                f"env {env_id!r} has action space {_one_line(act)}, which deepga does not play; it plays {SUPPORTED}"
            )
        low.flags.writeable = high.flags.writeable = False  # shared by every slot of this id
        spec = env.spec
        steps = None if spec is None or spec.max_episode_steps is None else int(spec.max_episode_steps)
        fps = env.metadata.get("render_fps")
        return _Facts(kind, shape, isinstance(act, spaces.Discrete), n, low, high, start, obs_start, steps,
                      None if fps is None else float(fps))
    finally:
        env.close()


def _check_spec(spec: EnvSpec) -> None:
    """EnvError unless `spec` is a Gymnasium-family spec, UnknownNameError unless its profile is known."""
    if spec.family not in ("mujoco", "gymnasium"):
        raise EnvError(f"GymSlots plays Gymnasium envs (families mujoco, gymnasium); {spec.id!r} is of family"
                       f" {spec.family!r}")
    if spec.profile not in PROFILES:
        raise UnknownNameError(
            f"profile {spec.profile!r} of {spec.id!r} is not a Gymnasium profile; choose one of {list(PROFILES)}"
        )


def env_info(spec: EnvSpec) -> EnvInfo:
    """Observation shape and outputs of a Gymnasium `spec` (builds the env once per id)."""
    _check_spec(spec)
    f = _facts(spec.game)
    dtype = "uint8" if f.obs_kind == "image" else "float32"
    return EnvInfo(f.obs_shape, dtype, f.n_outputs, "argmax" if f.discrete else "continuous")


class GymSlots(Slots):
    """`n_slots` episodes of one Gymnasium env stepped together; any slot can start a new episode at any time.

    Args:
        spec: a Gymnasium-family `EnvSpec` (its `game` is the Gymnasium id).
        n_slots: number of episodes played side by side.
        max_frames: episode cap in env steps; the id's registered limit caps
            it too (Humanoid: 1,000).
        num_threads: accepted for the slot API and checked; the slots step in
            this thread (the evaluator uses one process per core).

    An idle slot (ended or never started) is not stepped: it reports reward
    0, frames 0 and done False, and keeps its last observation.

    Example:
        >>> slots = GymSlots(resolve_env("CartPole-v1"), 2)
        >>> obs = slots.reset_slots(np.array([0, 1]), np.array([7, 8]))  # (2, 4) float32
        >>> obs, rewards, done, frames = slots.step(np.zeros(2, np.int64))
    """

    renders = True

    def __init__(self, spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1):
        _check_spec(spec)
        self.spec, self.env_id = spec, spec.id
        self.n_slots = check_int("n_slots", n_slots, 1, 4096)
        max_frames = check_int("max_frames", max_frames, 1, 2**31 - 1)
        check_int("num_threads", num_threads, 1, 1024)
        self._facts = f = _facts(spec.game)
        self.max_frames = min(max_frames, f.max_episode_steps or max_frames)  # the cap in force, in steps
        self.n_actions = f.n_outputs  # discrete actions, or outputs the network gives per step
        self.metadata = {"render_fps": f.render_fps} if f.render_fps else {}
        self._low, self._high = f.low, f.high
        self._envs = [_build(spec.game).unwrapped for _ in range(self.n_slots)]
        dtype = np.uint8 if f.obs_kind == "image" else np.float32
        self._obs = np.zeros((self.n_slots,) + f.obs_shape, dtype=dtype)  # each slot's latest observation
        self._steps = np.zeros(self.n_slots, dtype=np.int64)  # steps of each slot's current episode
        self._active = np.zeros(self.n_slots, dtype=bool)  # slot has an episode in progress

    @property
    def obs_shape(self) -> tuple[int, ...]:
        """Shape of one slot's observation: (obs_dim,), e.g. (348,) for Humanoid-v5, or (H, W, C)."""
        return self._obs.shape[1:]

    @property
    def obs_dtype(self) -> np.dtype:
        """numpy dtype of observations: float32 vectors, uint8 images."""
        return self._obs.dtype

    def _live(self) -> list:
        """The envs, or an EnvError once closed."""
        self._check_open()
        return self._envs

    def _store(self, slot: int, obs) -> None:
        """Write one env observation into slot `slot`'s row, as the network sees it."""
        if self._facts.obs_kind == "one-hot":
            self._obs[slot] = 0
            self._obs[slot, int(obs) - self._facts.obs_start] = 1
        else:
            self._obs[slot] = np.reshape(obs, self.obs_shape)

    def reset_slots(self, slots, seeds) -> np.ndarray:
        """Start a new episode in each of `slots` with the matching seed; other slots are untouched.

        Args:
            slots: distinct slot indices, any order.
            seeds: one integer seed in [0, 2**32) per slot, the episode's
                identity (``env.reset(seed=int(seed))``).

        Returns:
            Each new episode's first observation, in the order of `slots`.
        """
        envs = self._live()
        slots, seeds = check_reset_args(slots, seeds, self.n_slots)
        if slots.size == 0:
            return np.zeros((0,) + self.obs_shape, dtype=self._obs.dtype)
        for slot, seed in zip(slots.tolist(), seeds.tolist()):
            obs, _ = envs[slot].reset(seed=int(seed))
            self._store(slot, obs)
        self._steps[slots] = 0
        self._active[slots] = True
        return self._obs[slots]

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One env step in every live slot.

        Args:
            actions: int array (n_slots,) of action indices for a Discrete
                space; else float (n_slots, n_actions), the network's raw
                outputs, clipped here to the space's bounds. Idle slots'
                entries are ignored.

        Returns:
            ``(obs, rewards, done, frames)``: obs (n_slots, ...), a fresh
            array; rewards float64; done bool, True on the step that ends a
            slot's episode (terminated, truncated or cap), after which the
            slot is idle; frames int64, 1 for a live slot. Idle slots: their
            last observation, 0, False, 0.
        """
        envs = self._live()
        live = np.flatnonzero(self._active)
        if self._facts.discrete:
            played = check_actions(actions, self.n_slots, self.n_actions, self.env_id).astype(np.int64) + self._facts.start
        else:
            actions = check_continuous_actions(actions, self.n_slots, self.n_actions, self.env_id, live)
            played = np.clip(actions.astype(np.float32, copy=False), self._low, self._high)
        rewards = np.zeros(self.n_slots, dtype=np.float64)
        done = np.zeros(self.n_slots, dtype=bool)
        for slot in live.tolist():
            action = int(played[slot]) if self._facts.discrete else played[slot]
            obs, reward, terminated, truncated, _ = envs[slot].step(action)
            self._store(slot, obs)
            rewards[slot] = reward
            done[slot] = terminated or truncated
        self._steps[live] += 1
        done[live] |= self._steps[live] >= self.max_frames
        frames = self._active.astype(np.int64)
        self._active &= ~done
        return self._obs.copy(), rewards, done, frames

    def render(self, slot: int) -> np.ndarray:
        """uint8 (H, W, 3): the env's ``render()`` in "rgb_array" mode for slot `slot` (videos).

        The envs are built without a render mode (it costs nothing until a
        frame is drawn, and drawing never changes a trajectory); the first
        call switches the slot's env to "rgb_array".
        """
        env = self._live()[check_int("slot", slot, 0, self.n_slots - 1)]
        if env.render_mode is None:
            env.render_mode = "rgb_array"
        gymnasium = _gymnasium()
        try:
            frame = env.render()
        except (ImportError, gymnasium.error.DependencyNotInstalled) as e:
            raise DependencyMissingError(f"env {self.env_id!r} cannot draw its frames ({e}); install what it names") from None
        if frame is None:
            raise EnvError(f"env {self.env_id!r} draws no 'rgb_array' frames; it cannot be recorded")
        return np.asarray(frame, dtype=np.uint8)

    def _release(self) -> None:
        """Close every env."""
        for env in self._envs:
            env.close()
        self._envs = None


def make_slots(spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1) -> GymSlots:
    """The family hook `deepga_cli.envs.make_slots` calls for Gymnasium specs (the mujoco and gymnasium families)."""
    return GymSlots(spec, n_slots, max_frames, num_threads)
