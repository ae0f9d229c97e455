"""`deepga decode -o net.onnx | net.pt`: the exported network acts as deepga's own forward on recorded observations."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.engine import netexport
from deepga_cli.engine.evaluate import decode_net
from deepga_cli.engine.worker import EpisodeRunner
from deepga_cli.envs import resolve_env
from deepga_cli.genome import dga
from deepga_cli.genome.noise import NoiseSpec, NoiseTable
from deepga_cli.policies.registry import mlp
from deepga_cli.policies.torch_net import BatchedPolicy
from helpers import assert_one_error_line

VECTORS = Path(__file__).resolve().parents[1] / "formats" / "vectors"
ATARI = VECTORS / "genome-atari-large-3mut.dga"


@pytest.fixture(scope="module")
def table(noise_cache):
    return NoiseTable.open(NoiseSpec(length=1 << 23), cache_dir=noise_cache, build_missing=False)


@pytest.fixture(scope="module")
def recorded(table, tmp_path_factory):
    """A Frostbite genome (the golden one, two strong mutations on), its net, and 100 observations met playing it."""
    gf = dga.read_genome(ATARI)
    gf = dataclasses.replace(gf, genome=gf.genome.child(1_234_567, 0.05).child(2_345_678, 0.05))
    path = tmp_path_factory.mktemp("onnx") / "agent.dga"
    dga.write(path, gf)
    net = decode_net(gf, table)
    return path, net, netexport.recorded_observations(gf, net.theta, 100)


def _decode(tmp_path, table_cache, genome, name):
    out = tmp_path / name
    r = CliRunner().invoke(cli, ["decode", str(genome), "-o", str(out), "--cache-dir", str(table_cache)])
    assert r.exit_code == 0, r.output
    return out, r.output


def _close(actual: np.ndarray, ref: np.ndarray) -> None:
    """Within 1e-5 of deepga's outputs, scaled by their size past 1: float32 rounding of the 4M net's 7,744-long
    sums is ~1e-5 at outputs ~10 (deepga's own forward differs from a float64 one by 1.4e-5 there)."""
    np.testing.assert_allclose(actual, ref, rtol=0, atol=1e-5 * max(1.0, float(np.abs(ref).max())))


def _deepga_outputs(net, obs: np.ndarray) -> np.ndarray:
    """deepga's own forward: the workers' input step and batched policy, one individual, M observations."""
    runner = EpisodeRunner(resolve_env(net.env["id"], profile=net.env["profile"]), net.arch, None, 1, 1000,
                           obs_norm=net.obs_norm)
    try:
        x = runner.input(torch.as_tensor(obs))
    finally:
        runner.close()
    return BatchedPolicy(net.arch).forward(torch.as_tensor(net.theta)[None], x[None])[0].numpy()


def test_onnx_matches_deepga_forward_on_100_recorded_observations(recorded, noise_cache, tmp_path):
    onnxruntime = pytest.importorskip("onnxruntime")
    onnx = pytest.importorskip("onnx")
    genome, net, obs = recorded
    path, output = _decode(tmp_path, noise_cache, genome, "net.onnx")
    assert "opset 17" in output
    model = onnx.load(path)
    assert model.opset_import[0].version == 17
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["params_sha256"] in output and meta["env_id"] == "ALE/Frostbite-v5"
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    outputs, actions = session.run(["outputs", "action"], {"obs": obs})
    ref = _deepga_outputs(net, obs)
    assert outputs.shape == (100, 18) and actions.shape == (100,)
    _close(outputs, ref)
    assert np.array_equal(actions, ref.argmax(-1))
    assert len(set(actions.tolist())) > 3  # the screens and the actions vary


def test_pt_is_a_tensor_only_state_dict_for_policy_net(recorded, noise_cache, tmp_path):
    genome, net, obs = recorded
    path, _ = _decode(tmp_path, noise_cache, genome, "net.pt")
    state = torch.load(path, weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    module = netexport.PolicyNet(net.arch)
    module.load_state_dict(state)  # strict: the documented module has exactly these tensors
    ref = _deepga_outputs(net, obs)
    with torch.no_grad():
        out = module(torch.as_tensor(obs)).numpy()
    _close(out, ref)
    rebuilt = netexport.PolicyNet.from_state_dict(state)  # the architecture travels in the file too
    assert np.array_equal(rebuilt.act(torch.as_tensor(obs)).numpy(), ref.argmax(-1))


def test_obs_normalisation_travels_with_the_export(tmp_path):
    """A MuJoCo-style genome with stored input statistics: the .pt and ONNX nets normalise and clip as deepga does."""
    onnxruntime = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    arch = mlp((8,), 3, output="continuous")
    rng = np.random.default_rng(1)
    theta = (rng.standard_normal(arch.n_params) * 0.3).astype(np.float32)
    norm = (rng.standard_normal(8).astype(np.float32), (rng.random(8) + 0.1).astype(np.float32))
    net = netexport.policy_net(arch, theta, norm)
    obs = (rng.standard_normal((100, 8)) * 3).astype(np.float32)
    x = torch.clamp((torch.as_tensor(obs) - torch.as_tensor(norm[0])) / torch.as_tensor(norm[1]), -5, 5)
    ref = BatchedPolicy(arch).forward(torch.as_tensor(theta)[None], x[None])[0].numpy()
    netexport.save_pt(tmp_path / "n.pt", net)
    netexport.save_onnx(tmp_path / "n.onnx", net)
    with torch.no_grad():
        pt = netexport.PolicyNet.from_state_dict(torch.load(tmp_path / "n.pt", weights_only=True))
        np.testing.assert_allclose(pt(torch.as_tensor(obs)).numpy(), ref, atol=1e-5)
    (out,) = onnxruntime.InferenceSession(str(tmp_path / "n.onnx")).run(None, {"obs": obs})
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-5)


@pytest.mark.parametrize("name", ["net.txt", "net"])
def test_an_unknown_suffix_is_one_line_listing_the_formats(noise_cache, tmp_path, name):
    r = CliRunner().invoke(cli, ["decode", str(ATARI), "-o", str(tmp_path / name), "--cache-dir", str(noise_cache)])
    assert_one_error_line(r, ".h5", ".npz", ".onnx", ".pt")
    assert not (tmp_path / name).exists()


def test_format_option_overrides_the_suffix(noise_cache, tmp_path):
    import h5py

    out = tmp_path / "weights.bin"
    r = CliRunner().invoke(cli, ["decode", str(VECTORS / "genome-mlp-init.dga"), "-o", str(out), "--format", "h5",
                                 "--cache-dir", str(noise_cache)])
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        assert "params_sha256" in f.attrs
