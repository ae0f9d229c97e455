"""Continuous control end to end on Hopper: normalisation stored in genomes, exact replays, sigma schedules, errors."""

from __future__ import annotations


import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.engine import run as run_mod
from deepga_cli.engine.config import RunOptions, TrainConfig
from deepga_cli.engine.evaluate import evaluate
from deepga_cli.engine.obs_stats import compute_obs_stats
from deepga_cli.genome import dga
from deepga_cli.genome.decode import decode, decode_naive

HOP = TrainConfig(env="Hopper", arch="mlp", init="normc", population=6, truncation=2, sigma=0.02,
                  sigma_schedule=((3, 0.005),), episodes=2, elite_candidates=1, elite_episodes=0, frames=10**9,
                  generations=3, max_episode_frames=120, noise_length=1 << 22, obs_norm_policies=6, seed=11)


@pytest.fixture(scope="module")
def hop(tmp_path_factory, noise_cache):
    folder = tmp_path_factory.mktemp("hopper") / "run"
    run = run_mod.start(folder, HOP, RunOptions(workers=1, slots=4), cache_dir=noise_cache)
    records = list(run_mod.train(run))
    return folder, records, run


def test_normalisation_statistics_round_trip_through_the_genome(hop, noise_cache):
    folder, _, run = hop
    mean, std = compute_obs_stats(run.env_spec, run.arch, run.table, 6, 11, 120, n_slots=3)
    for f in ("elite.dga", "best.dga", "checkpoint.dga"):
        x = dga.read(folder / f)
        np.testing.assert_array_equal(x.obs_mean, mean)
        np.testing.assert_array_equal(x.obs_std, std)
    assert mean.shape == (11,) and (std >= 0.1).all()
    r = CliRunner().invoke(cli, ["decode", str(folder / "best.dga"), "-o", str(folder / "net.h5"),
                                 "--cache-dir", str(noise_cache)])
    assert r.exit_code == 0, r.output
    with h5py.File(folder / "net.h5") as h:
        np.testing.assert_array_equal(h["obs_norm/mean"][...], mean)


def test_a_genome_evaluated_twice_gives_the_same_returns(hop):
    folder, _, run = hop
    gf = dga.read_genome(folder / "best.dga")
    a = evaluate(gf, run.table, 3, seed=5, max_frames=120, workers=1, slots=2)
    b = evaluate(gf, run.table, 3, seed=5, max_frames=120, workers=2, slots=3)
    assert a.scores == b.scores and a.frames == b.frames
    assert len(set(a.scores)) > 1  # seeded random starts: different episodes, each reproducible


def test_sigma_schedule_is_in_every_mutation_and_decodes_exactly(hop):
    folder, records, run = hop
    pop = dga.read(folder / "checkpoint.dga")
    newest = pop.genomes[1]  # parents: the elite, then the best generation-3 offspring
    assert len(newest) >= 1 and newest.sigmas[-1] == np.float32(0.005)  # made in generation 3: the scheduled sigma
    for g in pop.genomes:
        assert set(np.asarray(g.sigmas, dtype=np.float32).tolist()) <= {np.float32(0.02), np.float32(0.005)}
        assert np.array_equal(decode(g, pop.arch, run.table), decode_naive(g, pop.arch, run.table))


@pytest.mark.parametrize("env,needle", [("user_envs:DictObservations-v0", "observation space Dict"),
                                        ("Humanoid-v9", "not known")])
def test_bad_continuous_env_is_one_clear_line(env, needle, tmp_path, noise_cache):
    r = CliRunner().invoke(cli, ["train", "--env", env, "--arch", "mlp", "--noise-length", str(1 << 22),
                                 "--cache-dir", str(noise_cache), "--out", str(tmp_path / "x")])
    assert r.exit_code != 0
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.output
