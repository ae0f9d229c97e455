"""Gymnasium slots (MuJoCo and any other env): names, spaces, equality with plain Gymnasium, determinism, caps; obs stats.

Hopper-v5 (11 numbers in, 3 out; random episodes end in tens of steps) stands
in for Humanoid wherever the size does not matter. Trajectories are compared
exactly, step by step.
"""

import functools
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
import torch

from deepga_cli.envs import registry
from deepga_cli.envs.gym import MUJOCO_ALIASES as ALIASES
from deepga_cli.envs.gym import MUJOCO_IDS as GAMES
from deepga_cli.envs.gym import GymSlots as MujocoSlots
from deepga_cli.envs.gym import env_info, lookup
from deepga_cli.envs.registry import EnvSpec
from deepga_cli.errors import EnvError, UnknownNameError

def spec(env_id: str, profile: str = "deepga-v1") -> EnvSpec:
    """A mujoco-family spec, built directly (independent of how registry.py resolves names)."""
    return EnvSpec(env_id, "mujoco", env_id, profile)


HOPPER = spec("Hopper-v5")


@functools.cache
def _actions(seed: int, n: int, dim: int) -> np.ndarray:
    """Per-episode actions, up to 3x beyond Hopper's [-1, 1] so that clipping matters."""
    return np.random.default_rng(seed).uniform(-3, 3, size=(n, dim)).astype(np.float32)


def _plain(env_id: str, seed: int, actions: np.ndarray, low, high):
    """One episode in a plain `gymnasium.make(id)` env with the clipped actions: (obs, rewards) until it ends."""
    env = gymnasium.make(env_id)
    obs, _ = env.reset(seed=seed)
    seen, rewards = [obs.astype(np.float32)], []
    for a in actions:
        obs, r, terminated, truncated, _ = env.step(np.clip(a, low, high))
        seen.append(obs.astype(np.float32))
        rewards.append(r)
        if terminated or truncated:
            break
    else:
        raise AssertionError("episode outlived the actions given")
    env.close()
    return np.stack(seen), np.array(rewards)


def _play(slots: MujocoSlots, schedule, n_steps: int, dim: int):
    """Play episodes (seeds in `schedule` order) refilling free slots at once; return {seed: (obs, rewards, frames)}."""
    queue, record, playing = list(schedule), {}, {}
    free = list(range(slots.n_slots))

    def refill():
        take = [(free.pop(0), queue.pop(0)) for _ in range(min(len(free), len(queue)))]
        if take:
            idx = np.array([s for s, _ in take])
            first = slots.reset_slots(idx, np.array([seed for _, seed in take]))
            for row, (s, seed) in enumerate(take):
                playing[s] = (seed, 0)
                record[seed] = ([first[row]], [], [])

    refill()
    while playing:
        acts = np.zeros((slots.n_slots, dim), np.float32)
        for s, (seed, t) in playing.items():
            acts[s] = _actions(seed, n_steps, dim)[t]
        idle = [s for s in range(slots.n_slots) if s not in playing]
        obs, rewards, done, frames = slots.step(acts)
        assert not done[idle].any() and not rewards[idle].any() and not frames[idle].any()
        for s in list(playing):
            seed, t = playing[s]
            record[seed][0].append(obs[s])
            record[seed][1].append(rewards[s])
            record[seed][2].append(frames[s])
            playing[s] = (seed, t + 1)
            if done[s]:
                del playing[s]
                free.append(s)
        refill()
    return {seed: (np.stack(o), np.array(r), np.array(f)) for seed, (o, r, f) in record.items()}


# --- names and spaces ---------------------------------------------------------------------------


def test_games_are_gymnasium_mujoco_ids_with_newest_aliases():
    assert ALIASES["Humanoid"] == "Humanoid-v5" and ALIASES["Hopper"] == "Hopper-v5"
    assert GAMES["Humanoid-v4"] == "Humanoid-v4" and GAMES["Humanoid-v5"] == "Humanoid-v5"
    assert "Humanoid-v3" not in GAMES and "Humanoid-v2" not in GAMES  # mujoco-py's: Gymnasium only names them
    assert "Pendulum-v1" not in GAMES and "Humanoid" not in GAMES and "CartPole-v1" not in GAMES
    for env_id in GAMES:
        assert GAMES[env_id] == env_id and gymnasium.spec(env_id).entry_point.startswith("gymnasium.envs.mujoco.")
    assert set(ALIASES.values()) <= set(GAMES)


def test_lookup_aliases_versions_and_other_gymnasium_ids():
    assert lookup("Humanoid") == lookup("humanoid") == lookup(" HUMANOID-v5 ") == "Humanoid-v5"
    assert lookup("humanoid-v4") == "Humanoid-v4"
    assert lookup("Pendulum-v1") == lookup("pendulum-v1") == "Pendulum-v1"
    assert lookup("MountainCarContinuous-v0") == "MountainCarContinuous-v0"
    assert lookup("Frostbite") is None and lookup("NoSuchEnv-v0") is None


def test_unsupported_spaces_and_mujoco_py_ids_are_refused_with_one_line():
    with pytest.raises(EnvError, match=r"'Blackjack-v1' has observation space Tuple\(.*which deepga does not play.*Discrete") as e:
        lookup("Blackjack-v1")
    assert "\n" not in str(e.value)
    with pytest.raises(EnvError, match=r"'Humanoid-v3' needs mujoco-py.*use 'Humanoid-v5'"):
        lookup("Humanoid-v3")
    assert registry.resolve_env("Blackjack-v1").family == "atari"  # ALE's Blackjack comes first, the version ignored


def test_importing_builds_no_env():
    code = "import sys, deepga_cli.envs.gym; print('mujoco' in sys.modules, 'gymnasium.envs.mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]


def test_missing_mujoco_names_the_pip_extra():
    code = (
        "import sys; sys.modules['mujoco'] = None\n"  # as if not installed
        "from deepga_cli.envs import gym\n"
        "from deepga_cli.errors import DependencyMissingError\n"
        "try:\n    gym.lookup('Humanoid-v5'); gym.env_info(gym.EnvSpec('Humanoid-v5', 'mujoco', 'Humanoid-v5'))\n"
        "except DependencyMissingError as e:\n    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "'Humanoid-v5' cannot be built" in out and "pip install mujoco 'gymnasium[mujoco]'" in out


@pytest.mark.parametrize("env_id, obs_dim", [("Humanoid-v5", 348), ("Humanoid-v4", 376)])
def test_env_info_humanoid(env_id, obs_dim):
    info = env_info(spec(env_id))
    assert (info.obs_shape, info.obs_dtype, info.n_outputs, info.output) == ((obs_dim,), "float32", 17, "continuous")


def test_spec_checks():
    with pytest.raises(UnknownNameError, match="profile 'paper-2018'.*deepga-v1"):
        MujocoSlots(spec("Hopper-v5", "paper-2018"), 1)
    with pytest.raises(EnvError, match="family 'atari'"):
        MujocoSlots(EnvSpec("ALE/Pong", "atari", "pong"), 1)


# --- slots ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", ["Hopper-v5", "Humanoid-v5", "Pendulum-v1"])
def test_slot_equals_plain_gymnasium_env(env_id):
    """Same seed and same clipped actions: the same observations, rewards and length as gymnasium.make(id)."""
    s = spec(env_id)
    with MujocoSlots(s, 3) as slots:
        dim = slots.n_actions
        got = _play(slots, [11, 12, 13, 14], 1000, dim)
        low, high = slots._low, slots._high
    for seed, (obs, rewards, frames) in got.items():
        want_obs, want_rewards = _plain(env_id, seed, _actions(seed, 1000, dim), low, high)
        np.testing.assert_array_equal(obs, want_obs)
        np.testing.assert_array_equal(rewards, want_rewards)
        assert (frames == 1).all()
    if env_id == "Pendulum-v1":  # never terminates: its registered 200-step limit caps it
        assert all(len(r) == 200 for _, r, _ in got.values())


def test_trajectory_depends_only_on_seed_and_actions():
    """Episodes replay bit for bit in other slots, after other episodes, with slots refilled mid-run."""
    with MujocoSlots(HOPPER, 3) as slots:
        first = _play(slots, [1, 2, 3, 4, 5, 6, 7], 1000, 3)  # 3 slots, refills while the others run
    with MujocoSlots(HOPPER, 2) as slots:
        second = _play(slots, [7, 5, 3, 1, 6, 4, 2], 1000, 3)  # other order, other slots, other neighbours
    with MujocoSlots(HOPPER, 1) as slots:
        alone = _play(slots, [4, 4], 1000, 3)  # after itself in the same slot
    lengths = {len(r) for _, r, _ in first.values()}
    assert len(lengths) > 1  # episodes of different lengths: refills happen mid-run
    for seed in first:
        for a, b in zip(first[seed], second[seed]):
            np.testing.assert_array_equal(a, b)
    for a, b in zip(first[4], alone[4]):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[1][0][0], first[2][0][0])  # the seed does pick the start


def test_cap_idle_slots_and_frames():
    with MujocoSlots(HOPPER, 2, max_frames=5) as slots:
        assert slots.max_frames == 5 and slots.obs_shape == (11,) and slots.obs_dtype == np.float32
        slots.reset_slots(np.array([1]), np.array([3]))
        zeros = np.zeros((2, 3), np.float32)
        for t in range(5):
            obs, rewards, done, frames = slots.step(zeros)  # Hopper stands for more than 5 steps at rest
            assert frames.tolist() == [0, 1] and done.tolist() == [False, t == 4]
            assert rewards[0] == 0 and rewards[1] != 0 and obs.dtype == np.float32 and obs.shape == (2, 11)
        assert not slots.active.any()
        again, rewards, done, frames = slots.step(zeros)
        np.testing.assert_array_equal(again, obs)  # idle slots keep their last observation
        assert not rewards.any() and not done.any() and not frames.any()
    with MujocoSlots(HOPPER, 1, max_frames=5000) as slots:
        assert slots.max_frames == 1000  # the registered limit caps the cap


def test_argument_errors():
    with MujocoSlots(HOPPER, 2) as slots:
        assert slots.reset_slots([], []).shape == (0, 11)
        slots.reset_slots(np.array([0]), np.array([1]))
        for bad in (np.zeros((2, 4), np.float32), np.zeros((2, 3), np.int64), np.zeros(2, np.float32)):
            with pytest.raises(EnvError, match=r"float actions of shape \(2, 3\)"):
                slots.step(bad)
        nan = np.zeros((2, 3), np.float32)
        nan[0, 1] = np.nan
        with pytest.raises(EnvError, match=r"finite; slots \[0\]"):
            slots.step(nan)
        nan[:] = 0
        nan[1, 0] = np.nan
        slots.step(nan)  # an idle slot's row is ignored
        with pytest.raises(EnvError, match="distinct"):
            slots.reset_slots(np.array([0, 0]), np.array([1, 2]))
        with pytest.raises(EnvError, match="slot indices"):
            slots.reset_slots(np.array([2]), np.array([1]))
        with pytest.raises(EnvError, match="episode seeds"):
            slots.reset_slots(np.array([1]), np.array([-1]))
    with pytest.raises(EnvError, match="closed"):
        slots.step(np.zeros((2, 3), np.float32))


# --- registry wiring -------------------------------------------------------------------------------


def test_resolve_env_keeps_versions():
    assert registry.resolve_env("Humanoid-v4") == spec("Humanoid-v4")
    assert registry.resolve_env("humanoid") == spec("Humanoid-v5")
    assert registry.resolve_env("Pendulum-v1") == EnvSpec("Pendulum-v1", "gymnasium", "Pendulum-v1")
    assert registry.env_info(registry.resolve_env("Humanoid")).obs_shape == (348,)
    with pytest.raises((UnknownNameError, EnvError)):
        registry.resolve_env("Humanoid-v9")  # not silently Humanoid-v5


# --- input normalisation statistics -------------------------------------------------------------------


@pytest.fixture(scope="module")
def hopper_net():
    from deepga_cli.genome.noise import NoiseSpec, NoiseTable
    from deepga_cli.policies.registry import mlp

    arch = mlp(input_shape=(11,), n_outputs=3)
    return arch, NoiseTable.in_memory(NoiseSpec(length=1 << 17))


def test_obs_stats_deterministic_and_independent_of_slots(hopper_net):
    from deepga_cli.engine.obs_stats import STD_FLOOR, compute_obs_stats

    arch, table = hopper_net
    runs = [compute_obs_stats(HOPPER, arch, table, 6, seed=5, max_frames=40, n_slots=k) for k in (4, 4, 1, 3, 32)]
    for mean, std in runs[1:]:
        np.testing.assert_array_equal(mean, runs[0][0])
        np.testing.assert_array_equal(std, runs[0][1])
    mean, std = runs[0]
    assert mean.dtype == std.dtype == np.float32 and mean.shape == (11,) and (std >= STD_FLOOR).all()
    other, _ = compute_obs_stats(HOPPER, arch, table, 6, seed=6, max_frames=40)
    assert not np.array_equal(other, mean)


def test_obs_stats_are_those_of_the_observations_acted_on(hopper_net):
    """Against a plain loop: each policy alone in gymnasium.make, stats of the observations it acted on."""
    from deepga_cli.engine.obs_stats import STD_FLOOR, compute_obs_stats, policy_offsets
    from deepga_cli.engine.seeding import episode_seeds
    from deepga_cli.genome.decode import init_params
    from deepga_cli.policies.torch_net import BatchedPolicy

    arch, table = hopper_net
    mean, std = compute_obs_stats(HOPPER, arch, table, 4, seed=9, max_frames=25, n_slots=2)
    policy, seen = BatchedPolicy(arch), []
    for i, offset in enumerate(policy_offsets(arch, table, 4, seed=9)):
        w = torch.from_numpy(init_params(arch, table, int(offset))).expand(2, -1)  # 2 rows, as the slots forward
        env = gymnasium.make("Hopper-v5")
        obs, _ = env.reset(seed=episode_seeds(9, "obs-stats", 0, i, 1)[0])
        for _ in range(25):
            x = torch.from_numpy(obs.astype(np.float32)).expand(2, 1, -1)
            seen.append(obs.astype(np.float32))
            obs, _, terminated, truncated, _ = env.step(np.clip(policy.act(w, x)[0, 0].numpy(), -1, 1))
            if terminated or truncated:
                break
    seen = np.stack(seen).astype(np.float64)
    np.testing.assert_allclose(mean, seen.mean(axis=0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(std, np.maximum(seen.std(axis=0), STD_FLOOR), rtol=1e-4, atol=1e-6)


def test_ale_ids_in_gymnasiums_registry_are_left_to_the_atari_family():
    """Once ale_py is imported its ids are in Gymnasium's registry: the lookup still answers as before."""
    import ale_py

    gymnasium.register_envs(ale_py)
    assert "Frostbite-v4" in gymnasium.registry
    assert lookup("Frostbite") is None and lookup("ALE/Frostbite-v5") is None
    assert registry.resolve_env("Frostbite-v4").family == "atari"
