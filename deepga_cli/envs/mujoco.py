"""MuJoCo continuous-control episode slots (Such et al. 2018, SI "Humanoid Locomotion").

The paper evolved a 2 x 256 tanh MLP for OpenAI Gym's Humanoid-v1: 376
numbers in, 17 joint torques out. Gym's v1 needed mujoco-py and is gone;
Gymnasium's Humanoid-v4 observes the same 376-number layout and Humanoid-v5
(the default, "Humanoid") 348: v5 drops 28 numbers that are always zero (the
world body's inertia, velocity and contact forces, the free joint's actuator
forces). Every Gymnasium MuJoCo id works the
same way, and so does any other Gymnasium id whose actions and observations
are 1-D continuous boxes (`lookup`), e.g. "Pendulum-v1".

Names. `GAMES` maps every id whose entry point is one of Gymnasium's MuJoCo
envs ("Humanoid-v5", "Humanoid-v4", "Hopper-v5", ...) to itself; `ALIASES`
maps each unversioned base name to its newest version ("Humanoid" ->
"Humanoid-v5").
The version is part of the name here, unlike Atari's: v4 and v5 observe
different vectors. Canonical ids are Gymnasium ids. Building the table reads
Gymnasium's registry only; no env is built at import.

Profile "deepga-v1", what one step is:
  - action: the network's raw outputs, clipped to the action space's
    [low, high] (Humanoid: [-0.4, 0.4]) before the env sees them. The paper's
    code handed its outputs to Gym unclipped and MuJoCo clamped the controls
    inside the simulation; clipping first gives the same motion, and also
    keeps Gymnasium's control cost (computed from the controls as given) in
    range;
  - observation: the env's own vector, cast to float32 (Gymnasium's MuJoCo
    envs return float64); no normalisation here: the engine's input
    normalisation (deepga_cli/engine/obs_stats.py) is the policy's business;
  - reward: the env's reward as is (float64), summed over the episode;
  - a "frame" is one env step (Humanoid: 5 MuJoCo substeps of 3 ms, one
    control decision). `step` reports 1 frame per step of a live slot.

Episode end. Each slot holds `gymnasium.make(id, disable_env_checker=True)
.unwrapped` and steps it directly: Gymnasium's wrappers (TimeLimit,
OrderEnforcing; the checker is off) cost ~2-5% of a Humanoid step here, and
the cap must be counted by the slot anyway, since a slot is refilled
mid-run. An episode ends when the env terminates (Humanoid: the torso leaves
1 < z < 2), when it truncates, or after `max_frames` steps, where the cap is
``min(max_frames, the id's registered max_episode_steps)``: the paper's code
took ``min(timestep_limit, env_timestep_limit)`` in the same way, so
Humanoid stops at 1,000 steps and Pendulum-v1 at 200 whatever is asked.

Reset, seeds, the key invariant. `reset_slots(slots, seeds)` calls
``env.reset(seed=int(seed))`` in each named slot: Gymnasium reseeds the
env's generator, MuJoCo's `mj_resetData` clears the whole simulation state
(warm starts included) and the initial pose noise is drawn from the new
generator. So an episode's trajectory depends only on its seed and its
actions, never on the slot or on what ran before in it; it equals what a plain
``gymnasium.make(id)`` env gives for that seed and those clipped actions
(tests/test_envs_mujoco.py checks both, refilling slots mid-run). Seeds are
uint32 (the engine's episode seeds); Gymnasium takes them as they are.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from deepga_cli.envs.atari import _check_int, check_reset_args
from deepga_cli.errors import DependencyMissingError, EnvError, UnknownNameError

if TYPE_CHECKING:
    from deepga_cli.envs.registry import EnvInfo, EnvSpec

PROFILES = ("deepga-v1",)
DEFAULT_PROFILE = "deepga-v1"
DEFAULT_MAX_FRAMES = 1000  # env steps: the 1,000-step limit of the MuJoCo locomotion tasks (the paper's Humanoid)
MUJOCO_ENTRY_POINT = "gymnasium.envs.mujoco."  # entry points of Gymnasium's own MuJoCo envs start so
INSTALL_HINT = "install them with `pip install mujoco 'gymnasium[mujoco]'` (the extra brings imageio, which it imports)"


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


GAMES: Mapping[str, str] = MappingProxyType({i: i for i in _mujoco_ids()})  # "Humanoid-v4" -> "Humanoid-v4", ...
ALIASES: Mapping[str, str] = _newest(GAMES)  # unversioned base name -> newest id: "Humanoid" -> "Humanoid-v5"
_BY_LOWER = {name.lower(): env_id for name, env_id in (*GAMES.items(), *ALIASES.items())}


def lookup(name: str) -> str | None:
    """The Gymnasium id a user named, or None if Gymnasium registers no such id.

    An id outside `GAMES` is built once (cached) to read its spaces.

    Args:
        name: a MuJoCo id from `GAMES` ("Humanoid-v4") or an alias from
            `ALIASES` ("Humanoid"), case-insensitive; or any other
            registered Gymnasium id ("Pendulum-v1", exact or differing only
            in case).

    Returns:
        The canonical Gymnasium id, e.g. "Humanoid-v5" for "humanoid".

    Raises:
        EnvError: the id is registered but cannot be played here: its actions
            or observations are not 1-D continuous boxes, or it is one of
            Gymnasium's mujoco-py ids (v2, v3).
        DependencyMissingError: building it needs a package that is missing.
    """
    typed = str(name).strip()
    hit = _BY_LOWER.get(typed.lower())
    if hit is not None:
        return hit
    registry = _gymnasium().registry
    env_id = typed if typed in registry else {k.lower(): k for k in registry}.get(typed.lower())
    if env_id is None:
        return None
    if not isinstance(registry[env_id].entry_point, str):  # Gymnasium's stubs for mujoco-py's v2/v3 ids
        base, _ = _version(env_id)
        instead = f"; use {ALIASES[base]!r}" if base in ALIASES else ""
        raise EnvError(f"env {env_id!r} needs mujoco-py, which Gymnasium no longer runs{instead}")
    _facts(env_id)  # raises EnvError unless both spaces are 1-D boxes
    return env_id


def _build(env_id: str):
    """``gymnasium.make(env_id, disable_env_checker=True)``, with missing packages turned into one clear error."""
    import warnings

    gymnasium = _gymnasium()
    try:
        with warnings.catch_warnings():  # "Humanoid-v4 is out of date", once per slot: v4 is asked for on purpose
            warnings.simplefilter("ignore", DeprecationWarning)
            return gymnasium.make(env_id, disable_env_checker=True)
    except (ImportError, gymnasium.error.DependencyNotInstalled) as e:
        if env_id in GAMES:
            raise DependencyMissingError(f"MuJoCo env {env_id!r} cannot be built ({e}); {INSTALL_HINT}") from None
        raise DependencyMissingError(
            f"Gymnasium env {env_id!r} needs a package that is not installed ({e}); install what Gymnasium names"
        ) from None
    except gymnasium.error.Error as e:
        raise EnvError(f"env {env_id!r} cannot be built: {e}") from None


@dataclass(frozen=True)
class _Facts:
    """What one env id's spaces and time limit are (read once per id)."""

    obs_dim: int
    act_dim: int
    low: np.ndarray  # float32 (act_dim,), the action space's bounds
    high: np.ndarray
    max_episode_steps: int | None  # the registered TimeLimit, None if it has none


def _is_box(space) -> bool:
    """Whether a Gymnasium space is a 1-D box of real numbers."""
    from gymnasium.spaces import Box

    return isinstance(space, Box) and len(space.shape) == 1 and np.issubdtype(space.dtype, np.floating)


@cache
def _facts(env_id: str) -> _Facts:
    """Build `env_id` once, check its spaces and read them; EnvError unless both are 1-D continuous boxes."""
    env = _build(env_id)
    try:
        act, obs = env.action_space, env.observation_space
        if not _is_box(act):
            raise EnvError(
                f"env {env_id!r} has action space {act}, but the mujoco family plays 1-D continuous (Box) actions"
                " only: the network's outputs are the actions; pick a continuous-control id such as 'Humanoid-v5'"
                " (Atari games go by their short name, e.g. 'Pong')"
            )
        if not _is_box(obs):
            raise EnvError(
                f"env {env_id!r} has observation space {obs}, but the mujoco family feeds the network a 1-D float"
                " vector; pick an id with a 1-D Box observation such as 'Humanoid-v5'"
            )
        spec = env.spec
        steps = None if spec is None or spec.max_episode_steps is None else int(spec.max_episode_steps)
        low, high = act.low.astype(np.float32), act.high.astype(np.float32)
        low.flags.writeable = high.flags.writeable = False  # shared by every slot of this id
        return _Facts(int(obs.shape[0]), int(act.shape[0]), low, high, steps)
    finally:
        env.close()


def _check_spec(spec: EnvSpec) -> None:
    """EnvError unless `spec` is of the mujoco family, UnknownNameError unless its profile is known."""
    if spec.family != "mujoco":
        raise EnvError(f"MujocoSlots plays mujoco-family envs; {spec.id!r} is of family {spec.family!r}")
    if spec.profile not in PROFILES:
        raise UnknownNameError(
            f"profile {spec.profile!r} of {spec.id!r} is not a MuJoCo profile; choose one of {list(PROFILES)}"
        )


def env_info(spec: EnvSpec) -> EnvInfo:
    """Observation size and action size of a mujoco-family `spec` (builds the env once per id)."""
    from deepga_cli.envs.registry import EnvInfo

    _check_spec(spec)
    f = _facts(spec.game)
    return EnvInfo((f.obs_dim,), "float32", f.act_dim, "continuous")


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


class MujocoSlots:
    """`n_slots` continuous-control episodes stepped together; any slot can start a new episode at any time.

    Args:
        spec: a mujoco-family `EnvSpec` (its `game` is the Gymnasium id).
        n_slots: number of episodes played side by side.
        max_frames: episode cap in env steps; the id's registered limit caps
            it too (Humanoid: 1,000).
        num_threads: accepted for the slot API and checked; the slots step in
            this thread (the evaluator uses one process per core).

    No slot has an episode until `reset_slots` gives it one. A slot whose
    episode has ended (or never started) is idle: it is not stepped, reports
    reward 0, frames 0 and done False, and keeps its last observation, until
    `reset_slots` starts its next episode.

    Example:
        >>> slots = MujocoSlots(EnvSpec("Humanoid-v5", "mujoco", "Humanoid-v5"), 2)
        >>> obs = slots.reset_slots(np.array([0, 1]), np.array([7, 8]))  # (2, 348) float32
        >>> obs, rewards, done, frames = slots.step(np.zeros((2, 17), np.float32))
    """

    def __init__(self, spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1):
        _check_spec(spec)
        self.spec = spec
        self.n_slots = _check_int("n_slots", n_slots, 1, 4096)
        max_frames = _check_int("max_frames", max_frames, 1, 2**31 - 1)
        _check_int("num_threads", num_threads, 1, 1024)
        f = _facts(spec.game)
        self.max_frames = min(max_frames, f.max_episode_steps or max_frames)  # the cap in force, in steps
        self.n_actions = f.act_dim  # outputs the network gives per step
        self._low, self._high = f.low, f.high
        self._envs = [_build(spec.game).unwrapped for _ in range(self.n_slots)]
        self._obs = np.zeros((self.n_slots, f.obs_dim), dtype=np.float32)  # each slot's latest observation
        self._steps = np.zeros(self.n_slots, dtype=np.int64)  # steps of each slot's current episode
        self._active = np.zeros(self.n_slots, dtype=bool)  # slot has an episode in progress

    @property
    def obs_shape(self) -> tuple[int]:
        """Shape of one slot's observation: (obs_dim,), e.g. (348,) for Humanoid-v5."""
        return self._obs.shape[1:]

    @property
    def obs_dtype(self):
        """numpy dtype of observations (float32)."""
        return np.dtype(np.float32)

    @property
    def active(self) -> np.ndarray:
        """Boolean mask of the slots with an episode in progress (a copy)."""
        return self._active.copy()

    def _live(self) -> list:
        """The envs, or an EnvError once closed."""
        if self._envs is None:
            raise EnvError(f"MujocoSlots of {self.spec.id!r} is closed; make a new one")
        return self._envs

    def reset_slots(self, slots, seeds) -> np.ndarray:
        """Start a new episode in each of `slots` with the matching seed; other slots are untouched.

        Args:
            slots: distinct slot indices, any order.
            seeds: one integer seed in [0, 2**32) per slot, the episode's
                identity (``env.reset(seed=int(seed))``).

        Returns:
            float32 array (len(slots), obs_dim): each new episode's first
            observation, in the order of `slots`.
        """
        envs = self._live()
        slots, seeds = check_reset_args(slots, seeds, self.n_slots)
        if slots.size == 0:
            return np.zeros((0,) + self.obs_shape, dtype=np.float32)
        for slot, seed in zip(slots.tolist(), seeds.tolist()):
            obs, _ = envs[slot].reset(seed=int(seed))
            self._obs[slot] = obs
        self._steps[slots] = 0
        self._active[slots] = True
        return self._obs[slots]

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One env step in every live slot.

        Args:
            actions: float array (n_slots, n_actions), the network's raw
                outputs; clipped here to the action space's bounds. Idle
                slots' rows are ignored.

        Returns:
            ``(obs, rewards, done, frames)``: obs float32 (n_slots, obs_dim), a
            fresh array; rewards float64; done bool, True on the step that ends
            a slot's episode (terminated, truncated or cap), after which the
            slot is idle; frames int64, 1 for a live slot. Idle slots: their
            last observation, 0, False, 0.
        """
        envs = self._live()
        live = np.flatnonzero(self._active)
        actions = check_continuous_actions(actions, self.n_slots, self.n_actions, self.spec.id, live)
        clipped = np.clip(actions.astype(np.float32, copy=False), self._low, self._high)
        rewards = np.zeros(self.n_slots, dtype=np.float64)
        done = np.zeros(self.n_slots, dtype=bool)
        obs_buf = self._obs
        for slot in live.tolist():
            obs, reward, terminated, truncated, _ = envs[slot].step(clipped[slot])
            obs_buf[slot] = obs
            rewards[slot] = reward
            done[slot] = terminated or truncated
        self._steps[live] += 1
        done[live] |= self._steps[live] >= self.max_frames
        frames = self._active.astype(np.int64)
        self._active &= ~done
        return obs_buf.copy(), rewards, done, frames

    def close(self) -> None:
        """Close every env; the slots cannot be used afterwards."""
        if self._envs is not None:
            for env in self._envs:
                env.close()
            self._envs = None

    def __enter__(self) -> MujocoSlots:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_slots(spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1) -> MujocoSlots:
    """The family hook `deepga_cli.envs.make_slots` calls for mujoco-family specs."""
    return MujocoSlots(spec, n_slots, max_frames, num_threads)
