"""The per-machine calibration of individuals in play (speed only): measured in a worker's loop, cached, forgotten."""

from __future__ import annotations

import json

import pytest
import torch

from deepga_cli.engine import calibrate
from deepga_cli.envs import EnvSpec, env_info, resolve_env
from deepga_cli.policies.registry import conv_tiny, mlp, nature_dqn


def test_calibration_is_measured_once_per_net_and_env_cached_and_forgotten_on_request(tmp_path, monkeypatch):
    frostbite, pong = resolve_env("Frostbite"), resolve_env("Pong")
    arch = nature_dqn(n_outputs=18)
    calls = []

    def fake(a, spec):
        calls.append((a.name, spec.name))
        return {"machine": calibrate.machine(), "workers": 2, "seconds": {"1": 3.0, "2": 2.0, "4": 2.05, "8": 2.5},
                "rows": 4, "measured": "now"}

    monkeypatch.setattr(calibrate, "measure", fake)
    monkeypatch.setattr(calibrate, "_MEMO", {})
    assert calibrate.individuals_in_play(arch, frostbite, 16, cache_dir=tmp_path) == 4  # 2.05 within 3% of 2.0: the larger
    assert calibrate.individuals_in_play(arch, frostbite, 3, cache_dir=tmp_path) == 2  # only K <= the slots
    assert calibrate.individuals_in_play(mlp(), frostbite, 16, cache_dir=tmp_path) == 16  # a small net: never measured
    assert calls == [("nature-dqn", "Frostbite")] and calibrate.path(tmp_path).exists()
    calibrate.individuals_in_play(arch, pong, 16, cache_dir=tmp_path)  # another env: its emulator runs between forwards
    assert calls[-1] == ("nature-dqn", "Pong") and len(calls) == 2
    calibrate._MEMO.clear()  # a new process reads the file
    assert calibrate.individuals_in_play(arch, frostbite, 16, cache_dir=tmp_path) == 4 and len(calls) == 2
    assert calibrate.forget(tmp_path) == 2  # `deepga train --recalibrate`
    assert calibrate.individuals_in_play(arch, frostbite, 16, cache_dir=tmp_path) == 4 and len(calls) == 3
    calibrate.path(tmp_path).write_text("{not json")  # a damaged file is measured again, never trusted
    calibrate._MEMO.clear()
    assert calibrate.individuals_in_play(arch, frostbite, 16, cache_dir=tmp_path) == 4 and len(calls) == 4
    doc = json.loads(calibrate.path(tmp_path).read_text())
    assert doc["version"] == calibrate.VERSION == 4  # older layouts (timed without the env step, or the GEMV) are not read


def test_calibration_times_every_candidate_in_the_envs_own_loop_on_this_machine():
    spec = resolve_env("Frostbite")
    arch = conv_tiny(n_outputs=env_info(spec).n_outputs, output="argmax")
    before = torch.get_num_threads()
    got = calibrate.measure(arch, spec, candidates=(1, 2, 4), workers=2, seconds=0.05, rounds=1)
    assert torch.get_num_threads() == before  # the caller's thread count is untouched
    assert sorted(got["seconds"]) == ["1", "2", "4"] and all(0 < s < 1 for s in got["seconds"].values())
    # an individual step includes its emulator step (4 frames of ALE): far above a tiny net's forward alone
    assert min(got["seconds"].values()) > 20e-6
    assert got["rows"] in (1, 2, 4) and got["workers"] == 2 and got["machine"] == calibrate.machine()
    assert got["env"] == [spec.id, spec.profile]
    assert calibrate.best_rows({1: 1.0, 2: 0.5, 16: 0.4}, 8) == 2 and calibrate.best_rows({2: 1.0}, 1) == 1


def test_a_failed_timing_process_is_one_clear_error():
    bogus = EnvSpec("ALE/NoSuchGame", "atari", "nosuchgame")
    with pytest.raises(calibrate.CalibrationError, match=r"calibration of individuals in play failed .*exit code"):
        calibrate.measure(conv_tiny(), bogus, candidates=(1,), workers=1, seconds=0.01, rounds=1)


def test_a_hung_timing_process_is_killed_and_one_clear_error(monkeypatch):
    monkeypatch.setattr(calibrate, "TIMEOUT_S", 0.3)  # shorter than a timing process takes to start
    spec = resolve_env("Frostbite")
    with pytest.raises(calibrate.CalibrationError, match=r"exit code -9"):
        calibrate.measure(conv_tiny(n_outputs=env_info(spec).n_outputs, output="argmax"), spec, candidates=(1,),
                          workers=1, seconds=0.01, rounds=1)


@pytest.fixture
def run_cache(tmp_path, noise_cache):
    """A cache folder of its own, with no calibration, whose noise/ is the session's tables."""
    folder = tmp_path / "cache"
    folder.mkdir()
    (folder / "noise").symlink_to(noise_cache / "noise", target_is_directory=True)
    return folder


def _fake_measure(monkeypatch, calls: list):
    def fake(a, spec):
        calls.append(a.name)
        return {"machine": calibrate.machine(), "workers": 2, "seconds": {"1": 1.0, "2": 0.9}, "rows": 2,
                "measured": "now"}

    monkeypatch.setattr(calibrate, "measure", fake)
    monkeypatch.setattr(calibrate, "_MEMO", {})


TINY_RUN = ["train", "--env", "Frostbite", "--arch", "nature-dqn", "--population", "2", "--truncation", "1",
            "--elite-candidates", "1", "--elite-episodes", "1", "--generations", "1", "--max-episode-frames", "60",
            "--noise-length", str(1 << 22), "--workers", "1", "--slots", "2", "--test-episodes", "0"]


def test_the_calibration_lies_beside_the_noise_table(tmp_path):
    assert calibrate.cache_dir_of(tmp_path / "cache" / "noise" / "paper-1g.bin") == tmp_path / "cache"
    assert calibrate.cache_dir_of(tmp_path / "tables" / "mine.bin") is None  # a --noise-file elsewhere: the default
    assert calibrate.cache_dir_of(None) is None


def test_train_recalibrate_flag_forgets_this_machines_calibration(tmp_path, monkeypatch, run_cache):
    from click.testing import CliRunner

    from deepga_cli.cli.main import cli

    monkeypatch.setenv("DEEPGA_CACHE_DIR", str(tmp_path / "default"))  # not the run's: never written
    calibrate._write("k", {"machine": calibrate.machine(), "seconds": {"2": 1.0}}, run_cache)
    calibrate._write("other", {"machine": {"cpu": "elsewhere"}, "seconds": {"2": 1.0}}, run_cache)
    calls = []
    _fake_measure(monkeypatch, calls)
    failed = CliRunner().invoke(cli, ["train", "--recalibrate", "--env", "NoSuchEnv", "--cache-dir", str(run_cache),
                                      "--out", str(tmp_path / "bad")])
    assert failed.exit_code != 0 and sorted(calibrate._read(run_cache)) == ["k", "other"]  # a failed start forgets nothing
    done = CliRunner().invoke(cli, TINY_RUN + ["--recalibrate", "--cache-dir", str(run_cache), "--out", str(tmp_path / "run")])
    assert done.exit_code == 0, done.output
    entries = calibrate._read(run_cache)
    assert "k" not in entries and "other" in entries  # this machine's entries gone, another machine's kept
    assert calls == ["nature-dqn"] and len(entries) == 2  # and this run's net measured again, in the same file
    assert not (tmp_path / "default" / calibrate.FILENAME).exists()


def test_train_says_when_it_calibrates_and_calibrates_once(tmp_path, monkeypatch, run_cache):
    from click.testing import CliRunner

    from deepga_cli.cli.main import cli

    calls = []
    _fake_measure(monkeypatch, calls)
    monkeypatch.setenv("DEEPGA_CACHE_DIR", str(tmp_path / "default"))
    args = TINY_RUN + ["--cache-dir", str(run_cache)]
    first = CliRunner().invoke(cli, args + ["--out", str(tmp_path / "a")])
    assert first.exit_code == 0, first.output
    assert "measuring how many individuals a worker keeps in play" in first.output and calls == ["nature-dqn"]
    assert calibrate.path(run_cache).exists() and not (tmp_path / "default" / calibrate.FILENAME).exists()
    calibrate._MEMO.clear()  # as a new process: the workers and the next run read the file beside the table
    second = CliRunner().invoke(cli, args + ["--out", str(tmp_path / "b")])
    assert second.exit_code == 0, second.output
    assert "measuring" not in second.output and calls == ["nature-dqn"]  # cached: measured once, said once
