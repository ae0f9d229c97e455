"""`deepga eval` end to end on Frostbite with a tiny cap: chunking, HDF5 weights, --record, one-line errors."""

from __future__ import annotations

import io
import json
import sys

import h5py
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from rich.console import Console

from deepga_cli.cli.eval_cmds import episode_progress
from deepga_cli.cli.main import cli
from deepga_cli.engine import evaluate as ev
from deepga_cli.engine import record
from deepga_cli.engine.worker import Episode
from deepga_cli.envs import env_info, resolve_env
from deepga_cli.errors import DependencyMissingError
from deepga_cli.genome import dga
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseSpec, NoiseTable
from deepga_cli.policies.registry import nature_dqn
from helpers import assert_one_error_line

EPISODES, CAP = 4, 1200  # init 12345 scores 60, 50, 50, 50 over ~1,150 frames: scores and lengths differ


@pytest.fixture(scope="module")
def files(tmp_path_factory, noise_cache):
    """A small Frostbite genome on the 2^22 prefix table, and its decoded HDF5 file."""
    folder = tmp_path_factory.mktemp("eval")
    table = NoiseTable.open(NoiseSpec(length=1 << 22), cache_dir=noise_cache)
    spec = resolve_env("Frostbite")
    arch = nature_dqn(n_outputs=env_info(spec).n_outputs)
    genome = Genome(12345, (1000, 2000), (0.05, 0.05))
    gf = dga.GenomeFile(genome, table.identity, arch, {"id": spec.id, "profile": spec.profile})
    dga.write(folder / "g.dga", gf)
    r = CliRunner().invoke(cli, ["decode", str(folder / "g.dga"), "-o", str(folder / "g.h5"), "--cache-dir", str(noise_cache)])
    assert r.exit_code == 0, r.output
    return folder, gf, table


def invoke(noise_cache, *args):
    return CliRunner().invoke(cli, ["eval", *map(str, args), "--cache-dir", str(noise_cache)])


def eval_json(noise_cache, path, *extra):
    r = invoke(noise_cache, path, "--episodes", EPISODES, "--max-frames", CAP, "--workers", 1, "--slots", 2, "--json", *extra)
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def reference(files, noise_cache):
    """The genome's scores through the CLI: the numbers every other way of playing must give."""
    return eval_json(noise_cache, files[0] / "g.dga")


def test_json_keys_and_scores_that_differ(reference):
    s = reference
    assert {"episodes", "scores", "mean", "median", "ci95_median", "frames", "source"} <= set(s)
    assert s["source"] == "dga" and s["episodes"] == EPISODES
    assert len(set(s["scores"])) > 1 and len(set(s["episode_frames"])) > 1  # so equality below means something
    assert all(f < CAP + 30 for f in s["episode_frames"])  # games end before the cap


@pytest.mark.parametrize("workers, slots", [(1, 1), (2, 3)])
def test_workers_and_slots_do_not_change_scores_and_progress_moves_per_episode(files, reference, workers, slots):
    _, gf, table = files
    calls = []
    s = ev.evaluate(gf, table, EPISODES, max_frames=CAP, workers=workers, slots=slots,
                    progress=lambda done, total: calls.append((done, total)))
    assert list(s.scores) == reference["scores"] and list(s.frames) == reference["episode_frames"]
    assert calls == [(done, EPISODES) for done in range(EPISODES + 1)]  # every finished episode, as it ends


def test_h5_scores_equal_the_genome_scores(files, noise_cache, reference):
    s = eval_json(noise_cache, files[0] / "g.h5")
    assert s["source"] == "h5"
    for key in ("scores", "episode_frames", "mean", "median", "ci95_median", "frames", "env"):
        assert s[key] == reference[key], key


def test_h5_in_worker_processes_equals_inline(files, reference):
    calls = []
    s = ev.evaluate_net(ev.load_net(files[0] / "g.h5"), EPISODES, max_frames=CAP, workers=2, slots=1,
                        progress=lambda done, total: calls.append(done))
    assert list(s.scores) == reference["scores"] and list(s.frames) == reference["episode_frames"]
    assert calls == list(range(EPISODES + 1))  # every finished episode, as it ends


def test_record_gif_is_episode_0(files, noise_cache, reference, tmp_path):
    from PIL import Image

    out = tmp_path / "ep0.gif"
    s = eval_json(noise_cache, files[0] / "g.dga", "--record", out)
    rec = s["record"]
    assert rec["score"] == reference["scores"][0] and rec["frames"] == reference["episode_frames"][0]
    assert rec["fps"] == 15
    with Image.open(out) as gif:
        assert gif.size == (160, 210) and gif.n_frames == rec["video_frames"]
        assert 4 * gif.n_frames <= rec["frames"] <= 4 * gif.n_frames + 30  # one frame per step of 4, plus <= 29 no-ops
        durations = []
        for i in range(3):
            gif.seek(i)
            durations.append(gif.info["duration"])
        assert sum(durations) == 200  # 3 frames at 15 fps, in 1/100 s steps: 7 + 6 + 7
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep0.gif"]  # no temporary left behind


def test_recorded_frames_are_the_emulator_screens(files, tmp_path):
    """The GIF holds the exact RGB screens `render` gave (exact palettes: an Atari screen has <= 128 colours)."""
    from PIL import Image

    _, gf, table = files
    net, spec = ev.decode_net(gf, table), resolve_env("Frostbite")
    runner = ev.net_runner(net, spec, 1, 200)
    screens = []
    episode = Episode(0, np.asarray(net.theta, np.float32), ev.eval_seeds(0, 1)[0])
    list(runner.run([episode], on_step=lambda slots: screens.append(slots.render(0))))
    runner.close()
    rec = record.record_episode(net, spec, tmp_path / "a.gif", max_frames=200)
    assert rec.video_frames == len(screens) and screens[0].shape == (210, 160, 3) and screens[0].dtype == np.uint8
    with Image.open(rec.path) as gif:
        for i in (0, len(screens) - 1):
            gif.seek(i)
            assert np.array_equal(np.asarray(gif.convert("RGB")), screens[i])


def test_record_mp4(files, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    _, gf, table = files
    rec = record.record_episode(ev.decode_net(gf, table), resolve_env("Frostbite"), tmp_path / "a.mp4", max_frames=120)
    assert rec.path.stat().st_size > 0 and rec.video_frames > 0
    assert [p.name for p in tmp_path.iterdir()] == ["a.mp4"]


def test_a_failed_recording_leaves_nothing(files, tmp_path, monkeypatch):
    from deepga_cli.envs.atari.snapshot import SnapshotSlots

    _, gf, table = files
    n = {"calls": 0}
    real = SnapshotSlots.render

    def failing(self, slot):
        n["calls"] += 1
        if n["calls"] > 5:
            raise OSError(28, "No space left on device")
        return real(self, slot)

    monkeypatch.setattr(SnapshotSlots, "render", failing)
    (tmp_path / "old.gif").write_bytes(b"old")
    with pytest.raises(OSError):
        record.record_episode(ev.decode_net(gf, table), resolve_env("Frostbite"), tmp_path / "old.gif", max_frames=200)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.gif"] and (tmp_path / "old.gif").read_bytes() == b"old"


def test_progress_bar_draws_on_a_terminal_only():
    buf = io.StringIO()
    with episode_progress(True, Console(file=buf, force_terminal=True, width=100)) as cb:
        cb(0, 4)
        cb(4, 4)
    assert "4/4" in buf.getvalue()
    with episode_progress(True, Console(file=io.StringIO(), force_terminal=False)) as cb:
        assert cb is None
    with episode_progress(False, Console(file=io.StringIO(), force_terminal=True)) as cb:
        assert cb is None


# --- bad input: one line each ------------------------------------------------------


def test_wrong_noise_table(files, noise_cache):
    other = noise_cache / "noise" / NoiseSpec(length=1 << 23).filename
    r = invoke(noise_cache, files[0] / "g.dga", "--episodes", 1, "--noise-file", other)
    assert_one_error_line(r, "noise table")


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA GPU is present")
@pytest.mark.parametrize("suffix", ["g.dga", "g.h5"])
def test_device_cuda_without_a_gpu(files, noise_cache, suffix):
    r = invoke(noise_cache, files[0] / suffix, "--episodes", 1, "--device", "cuda")
    assert_one_error_line(r, "--device cuda", "CUDA", "--device cpu")


def test_h5_that_is_not_a_deepga_export(tmp_path, noise_cache):
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.create_dataset("w", data=np.zeros(3, np.float32))
    r = invoke(noise_cache, tmp_path / "other.h5", "--episodes", 1)
    assert_one_error_line(r, "other.h5", "not a deepga export", "architecture", "deepga decode")


def test_h5_suffix_on_a_file_that_is_not_hdf5(tmp_path, noise_cache):
    (tmp_path / "x.h5").write_bytes(b"hello, not hdf5")
    r = invoke(noise_cache, tmp_path / "x.h5", "--episodes", 1)
    assert_one_error_line(r, "x.h5", "not an HDF5 file")


def test_h5_with_altered_weights(files, tmp_path, noise_cache):
    bad = tmp_path / "bad.h5"
    bad.write_bytes((files[0] / "g.h5").read_bytes())
    with h5py.File(bad, "r+") as f:
        f["conv1/w"][0, 0, 0, 0] += 1.0
    r = invoke(noise_cache, bad, "--episodes", 1)
    assert_one_error_line(r, "bad.h5", "params_sha256", "deepga decode")


def test_h5_without_a_checksum(files, tmp_path, noise_cache):
    bad = tmp_path / "nosum.h5"
    bad.write_bytes((files[0] / "g.h5").read_bytes())
    with h5py.File(bad, "r+") as f:
        del f.attrs["params_sha256"]
    r = invoke(noise_cache, bad, "--episodes", 1)
    assert_one_error_line(r, "nosum.h5", "params_sha256", "missing")


def test_genome_for_an_unknown_env(files, tmp_path, noise_cache):
    _, gf, _ = files
    dga.write(tmp_path / "x.dga", dga.GenomeFile(gf.genome, gf.noise, gf.arch, {"id": "ALE/Frostbyte", "profile": "deepga-v1"}))
    r = invoke(noise_cache, tmp_path / "x.dga", "--episodes", 1)
    assert_one_error_line(r, "x.dga", "ALE/Frostbyte", "Frostbite")


def test_genome_for_an_env_not_installed(files, tmp_path, noise_cache, monkeypatch):
    from deepga_cli.envs.atari import ale

    def missing():
        raise DependencyMissingError("Atari envs need ale-py >= 0.12 (import failed: no module); install it with `pip install ale-py`")

    monkeypatch.setattr(ale, "load_ale", missing)
    ale.action_names.cache_clear()
    try:
        r = invoke(noise_cache, files[0] / "g.dga", "--episodes", 1)
    finally:
        ale.action_names.cache_clear()
    assert_one_error_line(r, "g.dga", "ale-py", "pip install")


def test_network_that_does_not_fit_the_env(files, tmp_path, noise_cache):
    _, gf, _ = files
    dga.write(tmp_path / "pong.dga", dga.GenomeFile(gf.genome, gf.noise, gf.arch, {"id": "ALE/Pong", "profile": "deepga-v1"}))
    r = invoke(noise_cache, tmp_path / "pong.dga", "--episodes", 1)
    assert_one_error_line(r, "pong.dga", "outputs", "ALE/Pong")


def test_unknown_record_suffix(files, tmp_path, noise_cache):
    r = invoke(noise_cache, files[0] / "g.dga", "--episodes", 1, "--record", tmp_path / "x.avi")
    assert r.exit_code == 2
    assert_one_error_line(r, "--record", ".avi", ".gif")


@pytest.mark.parametrize("where", ["missing/x.gif", "file.txt/x.gif", "folder"])
def test_unwritable_record_path(files, tmp_path, noise_cache, where):
    (tmp_path / "file.txt").write_text("a file, not a folder")
    (tmp_path / "folder").mkdir()
    target = tmp_path / where
    if where == "folder":
        target = tmp_path / "folder.gif"
        target.mkdir()
    r = invoke(noise_cache, files[0] / "g.dga", "--episodes", 1, "--record", target)
    assert_one_error_line(r, "--record", str(target))
    assert "playing" not in r.stdout  # refused before anything was played


def test_mp4_without_imageio_ffmpeg(files, tmp_path, noise_cache, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails as if not installed
    r = invoke(noise_cache, files[0] / "g.dga", "--episodes", 1, "--record", tmp_path / "x.mp4")
    assert_one_error_line(r, 'pip install "deepga[video]"', ".gif")
    assert list(tmp_path.iterdir()) == []


def test_env_without_render_cannot_be_recorded(tmp_path):
    spec = resolve_env("Frostbite", profile="paper-2018")  # the authors' pipeline: its slots have no render(slot)
    info = env_info(spec)
    arch = nature_dqn(input_shape=info.obs_shape, n_outputs=info.n_outputs)
    net = ev.Net(arch, np.zeros(arch.n_params, np.float32), {"id": spec.id, "profile": spec.profile})
    with pytest.raises(record.RecordError, match="cannot be recorded"):
        record.record_episode(net, spec, tmp_path / "x.gif", max_frames=100)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("episodes", [1, 3])
def test_the_recorded_episode_is_the_evaluations_episode_0_with_either_kernel(tmp_path, noise_cache, episodes):
    """A Hard Maze return is a float sum of continuous moves, so it shows the dense kernel's last bits: the
    video of `eval --episodes N --record` replays episode 0 with the kernel that N episodes take."""
    from deepga_cli.policies.registry import mlp_small

    table = NoiseTable.open(NoiseSpec(length=1 << 22), cache_dir=noise_cache)
    spec = resolve_env("HardMaze")
    arch = mlp_small(env_info(spec).obs_shape, env_info(spec).n_outputs)
    gf = dga.GenomeFile(Genome(321, (4000,), (0.05,)), table.identity, arch, {"id": spec.id, "profile": spec.profile})
    dga.write(tmp_path / "m.dga", gf)
    r = invoke(noise_cache, tmp_path / "m.dga", "--episodes", episodes, "--max-frames", 120, "--workers", 1, "--json",
               "--record", tmp_path / "m.gif")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["record"]["score"] == s["scores"][0] and s["record"]["frames"] == s["episode_frames"][0]
    one = ev.evaluate(gf, table, 1, max_frames=120).scores[0]
    several = ev.evaluate(gf, table, 3, max_frames=120).scores[0]
    from deepga_cli.policies.torch_net import BatchedPolicy

    if BatchedPolicy(arch).shared_rows(2) >= 2:  # several episodes take the matrix kernel on this machine
        assert one != several  # the two kernels' last bits: else this test could not fail
