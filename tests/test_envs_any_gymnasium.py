"""Any Gymnasium env trains, evaluates and records: discrete actions, image observations, a user's own `module:Id`.

The user's envs are in tests/user_envs.py ("PickSide": pick the larger of two numbers, 16 steps); this
folder is on sys.path as a user's project would be, and is put on PYTHONPATH for fresh processes.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.engine import run as run_mod
from deepga_cli.engine.config import RunOptions, TrainConfig
from deepga_cli.engine.network_choice import choose_network
from deepga_cli.engine.presets import PRESETS
from deepga_cli.envs import EnvSpec, env_info, make_slots, resolve_env
from deepga_cli.errors import EnvError, UnknownNameError
from helpers import assert_one_error_line, files, timing_free

TESTS = Path(__file__).resolve().parent
USER = "user_envs:PickSide-v0"
CONFIG = TrainConfig(env=USER, arch="mlp-small", population=8, truncation=3, sigma=0.05, elite_candidates=2,
                     elite_episodes=2, frames=10**9, generations=3, max_episode_frames=1000, noise_length=1 << 22,
                     seed=3)


# --- names ----------------------------------------------------------------------------------------------------


def test_module_id_imports_the_module_and_keeps_it_in_the_id():
    spec = resolve_env(USER)
    assert spec == EnvSpec(USER, "gymnasium", USER, "deepga-v1")
    assert resolve_env("user_envs:pickside-v0") == resolve_env("user_envs:PickSide") == spec  # case, newest version
    info = env_info(spec)
    assert (info.obs_shape, info.obs_dtype, info.n_outputs, info.output) == ((2,), "float32", 2, "argmax")


def test_a_module_that_cannot_be_imported_or_registers_nothing_is_one_line():
    with pytest.raises(UnknownNameError, match=r"module 'no_such_module' cannot be imported") as e:
        resolve_env("no_such_module:Thing-v0")
    assert "\n" not in str(e.value)
    with pytest.raises(UnknownNameError, match=r"importing 'user_envs' registered no Gymnasium id 'Nothing-v0'"):
        resolve_env("user_envs:Nothing-v0")


@pytest.mark.parametrize("env_id, space, kind", [
    ("user_envs:DictObservations-v0", "Dict", "observation"),
    ("user_envs:MultiDiscreteActions-v0", "MultiDiscrete", "action"),
])
def test_unsupported_spaces_are_one_line_naming_the_space_and_what_is_supported(env_id, space, kind):
    with pytest.raises(EnvError) as e:
        resolve_env(env_id)
    text = str(e.value)
    assert "\n" not in text and f"{kind} space {space}" in text
    assert "Discrete (the argmax of the outputs)" in text and "uint8 Box (H, W[, C]) (an image)" in text


def test_deepga_envs_lists_every_family_and_says_any_id_works():
    r = CliRunner().invoke(cli, ["envs"])
    assert r.exit_code == 0, r.output
    assert "Humanoid, " in r.output and "Hopper" in r.output  # the MuJoCo line is not empty
    assert "HardMaze, ImageHardMaze" in r.output and "Frostbite" in r.output
    assert "Any other registered Gymnasium id" in r.output and "module:EnvId" in r.output
    r = CliRunner().invoke(cli, ["envs", "--all"])
    assert "Humanoid-v4" in r.output and "Humanoid-v5" in r.output and "MsPacman" in r.output


# --- slots ----------------------------------------------------------------------------------------------------


def _plain(env_id: str, seed: int, actions) -> tuple[list, list]:
    env = gymnasium.make(env_id)
    obs, _ = env.reset(seed=seed)
    seen, rewards = [obs], []
    for a in actions:
        obs, r, terminated, truncated, _ = env.step(int(a))
        seen.append(obs)
        rewards.append(r)
        if terminated or truncated:
            break
    return seen, rewards


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Acrobot-v1", USER])
def test_discrete_slots_equal_plain_gymnasium_with_refills(env_id):
    """Same seed and actions: the plain env's observations and rewards, in any slot, slots refilled mid-run."""
    spec = resolve_env(env_id)
    rng = np.random.default_rng(0)
    actions = {seed: rng.integers(0, env_info(spec).n_outputs, 600) for seed in (5, 6, 7)}
    with make_slots(spec, 2, 1000) as slots:
        got = {5: ([], []), 6: ([], [])}
        obs = slots.reset_slots(np.array([0, 1]), np.array([5, 6]))
        where, t = {0: 5, 1: 6}, {0: 0, 1: 0}
        for s in (0, 1):
            got[where[s]][0].append(obs[s])
        pending = [7]
        while where:
            a = np.array([actions[where.get(s, 5)][t.get(s, 0)] for s in range(2)], dtype=np.int64)
            obs, rewards, done, frames = slots.step(a)
            for s in list(where):
                got[where[s]][0].append(obs[s])
                got[where[s]][1].append(rewards[s])
                t[s] += 1
                assert frames[s] == 1
                if done[s]:
                    del where[s]
                    if pending:
                        seed = pending.pop()
                        got[seed] = ([], [])
                        where[s], t[s] = seed, 0
                        got[seed][0].append(slots.reset_slots(np.array([s]), np.array([seed]))[0])
    for seed, (seen, rewards) in got.items():
        want_obs, want_rewards = _plain(env_id, seed, actions[seed])
        np.testing.assert_array_equal(np.stack(seen), np.stack(want_obs).astype(np.float32))
        np.testing.assert_array_equal(rewards, want_rewards)


def test_image_observations_are_uint8_hwc_and_discrete_actions_are_checked():
    spec = resolve_env("user_envs:PickSideImage-v0")
    info = env_info(spec)
    assert (info.obs_shape, info.obs_dtype, info.output) == ((24, 24, 3), "uint8", "argmax")
    with make_slots(spec, 2, 50) as slots:
        obs = slots.reset_slots(np.array([0, 1]), np.array([1, 2]))
        assert obs.dtype == np.uint8 and obs.shape == (2, 24, 24, 3)
        with pytest.raises(EnvError, match=r"must be in \[0, 1\]"):
            slots.step(np.array([0, 2]))
        with pytest.raises(EnvError, match="integer action per slot"):
            slots.step(np.zeros((2, 2), np.float32))


def test_default_network_follows_the_spaces_and_keeps_a_fitting_preset():
    atari = PRESETS["atari"]  # atari-large
    assert choose_network(atari.replace(env="CartPole-v1")).config.arch == "mlp"
    assert choose_network(atari.replace(env="Pendulum-v1")).config.arch == "mlp"
    assert choose_network(atari.replace(env="HardMaze")).config.arch == "mlp-small"
    assert choose_network(atari.replace(env="user_envs:PickSideImage-v0")).config.arch == "atari-large"  # fits
    assert choose_network(PRESETS["hard-maze"].replace(env="user_envs:PickSideImage-v0")).config.arch == "conv-small"
    kept = choose_network(atari.replace(env="ImageHardMaze"))  # a conv net on images: the preset's, as before
    assert kept.config.arch == "atari-large" and kept.reason is None
    assert choose_network(PRESETS["quickstart"].replace(env="Pong")).config.arch == "nature-dqn"
    assert choose_network(PRESETS["hard-maze"].replace(env="CartPole-v1")).config.arch == "mlp-small"
    assert "vector observations of CartPole-v1" in choose_network(atari.replace(env="CartPole-v1")).reason


# --- training a user's env by module:Id ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def straight(tmp_path_factory, noise_cache):
    folder = tmp_path_factory.mktemp("user-env") / "run"
    run = run_mod.start(folder, CONFIG, RunOptions(workers=1, slots=4), cache_dir=noise_cache)
    records = list(run_mod.train(run))
    return folder, records


def test_a_user_env_trains_and_learns(straight):
    folder, records = straight
    assert len(records) == 3
    assert records[-1]["best_score"] > 8  # above chance (8 of 16) after 3 generations
    assert records[0]["frames"] > 0


def test_two_workers_give_the_same_run(straight, tmp_path, noise_cache):
    folder, _ = straight
    other = tmp_path / "two"
    run = run_mod.start(other, CONFIG, RunOptions(workers=2, slots=3), cache_dir=noise_cache)
    list(run_mod.train(run))
    assert timing_free(other) == timing_free(folder)
    assert files(other) == files(folder)


def test_resume_is_exact(straight, tmp_path, noise_cache):
    folder, _ = straight
    part = tmp_path / "part"
    run = run_mod.start(part, CONFIG.replace(generations=1), RunOptions(workers=1, slots=4), cache_dir=noise_cache)
    list(run_mod.train(run))
    run = run_mod.resume(part, generations=3, options=RunOptions(workers=1, slots=4), cache_dir=noise_cache)
    list(run_mod.train(run))
    assert timing_free(part) == timing_free(folder)
    assert files(part) == files(folder)


def _fresh(*args, cwd: Path) -> subprocess.CompletedProcess:
    """`deepga ARGS` in a new process whose path has the user's module, as in their project."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "deepga_cli", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=300)


def test_eval_record_and_decode_work_in_a_fresh_process(straight, tmp_path, noise_cache):
    folder, _ = straight
    r = _fresh("eval", folder / "best.dga", "--episodes", 3, "--workers", 1, "--record", tmp_path / "ep.gif",
               "--cache-dir", noise_cache, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert USER in r.stdout and "score over 3 episodes" in r.stdout
    assert (tmp_path / "ep.gif").stat().st_size > 0
    r = _fresh("decode", folder / "best.dga", "-o", tmp_path / "net.h5", "--cache-dir", noise_cache, cwd=tmp_path)
    assert r.returncode == 0, r.stderr


def test_cli_train_says_which_network_it_chose(tmp_path, noise_cache):
    r = CliRunner().invoke(cli, ["train", "--env", USER, "--population", 4, "--truncation", 2, "--generations", 1,
                                 "--noise-length", 1 << 22, "--elite-candidates", 1, "--elite-episodes", 0,
                                 "--workers", 1, "--out", tmp_path / "run", "--cache-dir", noise_cache])
    assert r.exit_code == 0, r.output
    first = r.output.splitlines()[0]
    assert first.startswith("network mlp: the default for the vector observations of user_envs:PickSide-v0"), first


def test_cli_refuses_an_unsupported_space_in_one_line(tmp_path, noise_cache):
    r = CliRunner().invoke(cli, ["train", "--env", "user_envs:DictObservations-v0", "--out", tmp_path / "run",
                                 "--cache-dir", noise_cache])
    assert_one_error_line(r, "user_envs:DictObservations-v0", "observation space Dict", "it plays")


def test_a_missing_render_dependency_is_one_clear_error(monkeypatch):
    from deepga_cli.errors import DependencyMissingError

    def render():
        raise gymnasium.error.DependencyNotInstalled('pygame is not installed, run `pip install "gymnasium[classic-control]"`')

    with make_slots(resolve_env("CartPole-v1"), 1, 50) as slots:
        slots.reset_slots(np.array([0]), np.array([1]))
        assert slots.renders and slots.metadata["render_fps"] == 50
        monkeypatch.setattr(slots._envs[0], "render", render)
        with pytest.raises(DependencyMissingError, match=r"'CartPole-v1' cannot draw its frames \(pygame"):
            slots.render(0)
