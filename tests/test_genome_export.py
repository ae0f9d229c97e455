"""Exporting decoded weights: HDF5 (one float32 dataset per tensor) and .npz, with their attributes."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from deepga_cli.genome import dga, export
from deepga_cli.genome.decode import decode
from deepga_cli.genome.noise import NoiseSpec, NoiseTable

VECTORS = Path(__file__).resolve().parents[1] / "formats" / "vectors"
GOLDEN = json.loads((VECTORS / "vectors.json").read_text())["files"]
ATTRIBUTES = {
    "dga_format_version", "genome_sha256", "file_sha256", "noise_generator", "noise_seed", "noise_length",
    "noise_sha256", "architecture", "env_id", "env_profile", "params_sha256", "n_params",
}


@pytest.fixture(scope="session")
def table(tmp_path_factory):
    return NoiseTable.open(NoiseSpec(length=1 << 23), cache_dir=tmp_path_factory.getbasetemp() / "deepga-cache")


def golden(name, table):
    data = (VECTORS / name).read_bytes()
    gf = dga.loads(data)
    return data, gf, decode(gf.genome, gf.arch, table)


def test_params_sha256_is_sha256_of_the_flat_little_endian_float32():
    theta = np.array([1.0, -0.0, 2.5], dtype=np.float32)
    assert export.params_sha256(theta) == hashlib.sha256(theta.astype("<f4").tobytes()).hexdigest()
    assert export.params_sha256(theta.astype(">f4")) == export.params_sha256(theta)


@pytest.mark.parametrize("name", ["genome-atari-large-3mut.dga", "genome-mlp-5mut.dga"])
def test_hdf5_export(tmp_path, table, name):
    data, gf, theta = golden(name, table)
    out = tmp_path / "w.h5"
    attrs = export.export(out, gf, theta, hashlib.sha256(data).hexdigest())
    assert set(attrs) == ATTRIBUTES
    with h5py.File(out, "r") as f:
        datasets = {}
        f.visititems(lambda k, v: datasets.__setitem__(k, v[()]) if isinstance(v, h5py.Dataset) else None)
        stored = dict(f.attrs)
    tensors = gf.arch.tensors()
    weight_names = {t.name for t in tensors}
    for t in tensors:
        a = datasets[t.name]
        assert a.dtype == np.float32 and a.shape == t.shape, t.name
        assert np.array_equal(a.ravel().view(np.uint32), theta[t.offset : t.offset + t.size].view(np.uint32))
    extra = set(datasets) - weight_names
    assert extra == ({"obs_norm/mean", "obs_norm/std"} if gf.obs_mean is not None else set())
    assert set(stored) == ATTRIBUTES
    assert stored["params_sha256"] == GOLDEN[name]["params_sha256"] == export.params_sha256(theta)
    assert stored["file_sha256"] == GOLDEN[name]["sha256"]
    assert stored["genome_sha256"] == gf.genome.digest()
    assert stored["noise_sha256"] == gf.noise.sha256 and stored["noise_length"] == 1 << 23
    assert stored["n_params"] == GOLDEN[name]["n_params"] and stored["dga_format_version"] == 1
    assert stored["env_id"] == gf.env["id"]
    arch, flat, read_attrs = export.load_h5(out)
    assert arch == gf.arch and np.array_equal(flat.view(np.uint32), theta.view(np.uint32))
    assert read_attrs["params_sha256"] == stored["params_sha256"]
    assert not list(tmp_path.glob(".*.tmp"))


def test_npz_export(tmp_path, table):
    name = "genome-mlp-5mut.dga"
    data, gf, theta = golden(name, table)
    out = tmp_path / "w.npz"
    export.export(out, gf, theta, hashlib.sha256(data).hexdigest(), fmt="npz")
    with np.load(out, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    attrs = json.loads(arrays.pop("__attributes__").tobytes())
    assert set(attrs) == ATTRIBUTES and attrs["params_sha256"] == GOLDEN[name]["params_sha256"]
    assert set(arrays) == {t.name.replace("/", ".") for t in gf.arch.tensors()} | {"obs_norm.mean", "obs_norm.std"}
    flat = np.concatenate([arrays[t.name.replace("/", ".")].ravel() for t in gf.arch.tensors()])
    assert flat.dtype == np.float32 and export.params_sha256(flat) == attrs["params_sha256"]
    np.testing.assert_array_equal(arrays["obs_norm.std"], gf.obs_std)


def test_tensors_of_are_views_in_layout_order(table):
    _, gf, theta = golden("genome-mlp-init.dga", table)
    named = export.tensors_of(gf.arch, theta)
    assert list(named) == [t.name for t in gf.arch.tensors()]
    assert all(np.shares_memory(v, theta) for v in named.values())
