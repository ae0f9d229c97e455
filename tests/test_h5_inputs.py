"""HDF5 input trusts nothing: the crafted files of issue 20 (points 1 and 2), each refused in one line.

Point 1: files that made `deepga eval` read other files (external links,
virtual datasets, external raw storage); point 2: files that crashed the
reader with a traceback (an array attribute, a group for a tensor, a link
loop, flipped bytes, obs_norm of the wrong length, never-written datasets,
an int dataset).  Every one is now a WeightsFileError naming the file.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.engine import evaluate as ev
from deepga_cli.errors import WeightsChecksumError, WeightsFileError, WeightsLayoutError, WeightsOutsideFileError
from deepga_cli.genome import dga, export
from deepga_cli.genome.decode import decode
from deepga_cli.genome.noise import NoiseSpec, NoiseTable
from helpers import assert_one_error_line

VECTORS = Path(__file__).resolve().parents[1] / "formats" / "vectors"
TENSOR = "fc/w"  # a tensor of the golden MLP (8 inputs, 16 hidden, 4 outputs), shape (8, 16)


@pytest.fixture(scope="module")
def good(tmp_path_factory, noise_cache) -> Path:
    """A genuine export of the golden MLP genome (it records obs_norm)."""
    data = (VECTORS / "genome-mlp-5mut.dga").read_bytes()
    gf = dga.loads(data)
    table = NoiseTable.open(NoiseSpec(length=1 << 23), cache_dir=noise_cache, build_missing=False)
    out = tmp_path_factory.mktemp("h5") / "good.h5"
    export.export(out, gf, decode(gf.genome, gf.arch, table), hashlib.sha256(data).hexdigest())
    return out


def crafted(good: Path, tmp_path: Path, edit, name: str = "crafted.h5") -> Path:
    """A copy of `good` changed by `edit(f)` (f open read-write)."""
    path = tmp_path / name
    shutil.copy(good, path)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


def weights_of(good: Path) -> np.ndarray:
    with h5py.File(good, "r") as f:
        return f[TENSOR][()]


def refused(path: Path, error=WeightsFileError, *fragments):
    with pytest.raises(error) as info:
        export.read_h5(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


def test_the_genuine_file_reads_back_exactly(good):
    w = export.read_h5(good)
    assert export.params_sha256(w.theta) == w.attrs["params_sha256"]
    assert w.env == {"id": "LunarLander-v3", "profile": "deepga-v1"}
    assert w.obs_norm is not None and w.obs_norm[0].shape == (8,) and w.obs_norm[0].dtype == np.float32
    net = ev.load_net(good)
    assert np.array_equal(net.theta.view(np.uint32), w.theta.view(np.uint32))


# --- point 1: nothing outside the file is read ---------------------------------------


def test_an_external_link_is_refused(good, tmp_path):
    other = tmp_path / "elsewhere" / "real.h5"
    other.parent.mkdir()
    with h5py.File(other, "w") as f:
        f[TENSOR] = weights_of(good)  # the right weights, so following the link would pass the checksum

    def edit(f):
        del f[TENSOR]
        f[TENSOR] = h5py.ExternalLink(str(other), TENSOR)

    refused(crafted(good, tmp_path, edit), WeightsOutsideFileError, TENSOR, "external link", "deepga decode")


def test_a_soft_link_to_an_external_link_is_refused(good, tmp_path):
    def edit(f):
        del f[TENSOR]
        f["ext"] = h5py.ExternalLink(str(tmp_path / "elsewhere.h5"), TENSOR)
        f[TENSOR] = h5py.SoftLink("/ext")

    refused(crafted(good, tmp_path, edit), WeightsOutsideFileError, "external link")


def test_a_soft_link_loop_is_refused(good, tmp_path):
    def edit(f):
        del f[TENSOR]
        f["a"] = h5py.SoftLink("/b")
        f["b"] = h5py.SoftLink("/a")
        f[TENSOR] = h5py.SoftLink("/a")

    refused(crafted(good, tmp_path, edit), WeightsOutsideFileError, "soft links loop")


def test_a_soft_link_inside_the_file_is_followed(good, tmp_path):
    def edit(f):
        f.move(TENSOR, "/stash")
        f[TENSOR] = h5py.SoftLink("/stash")

    w = export.read_h5(crafted(good, tmp_path, edit))
    assert export.params_sha256(w.theta) == export.read_h5(good).attrs["params_sha256"]


def test_a_virtual_dataset_is_refused(good, tmp_path):
    other = tmp_path / "source.h5"
    with h5py.File(other, "w") as f:
        f["x"] = weights_of(good)

    def edit(f):
        del f[TENSOR]
        layout = h5py.VirtualLayout(shape=(8, 16), dtype="f4")
        layout[:] = h5py.VirtualSource(str(other), "x", shape=(8, 16))
        f["fc"].create_virtual_dataset("w", layout)

    refused(crafted(good, tmp_path, edit), WeightsOutsideFileError, TENSOR, "virtual")


def test_external_raw_storage_is_refused(good, tmp_path):
    raw = tmp_path / "raw.bin"
    raw.write_bytes(weights_of(good).astype("<f4").tobytes())  # the right bytes, in another file

    def edit(f):
        del f[TENSOR]
        f["fc"].create_dataset("w", shape=(8, 16), dtype="<f4", external=[(str(raw), 0, 8 * 16 * 4)])

    refused(crafted(good, tmp_path, edit), WeightsOutsideFileError, TENSOR, "external file")


def test_a_filtered_dataset_is_refused(good, tmp_path):
    def edit(f):
        data = f[TENSOR][()]
        del f[TENSOR]
        f["fc"].create_dataset("w", data=data, compression="gzip", chunks=(4, 16))

    refused(crafted(good, tmp_path, edit), WeightsOutsideFileError, TENSOR, "filter", "deflate")


# --- point 2: every malformed file is one line -----------------------------------------


def test_params_sha256_as_an_array_is_refused(good, tmp_path):
    def edit(f):
        f.attrs["params_sha256"] = np.array([1, 2, 3])

    refused(crafted(good, tmp_path, edit), WeightsLayoutError, "params_sha256 must be a string", "shape (3,)")


@pytest.mark.parametrize("name, value, rule", [
    ("env_id", 7, "env_id must be a string"),
    ("n_params", "many", "n_params must be an integer"),
    ("env_profile", np.bytes_(b"\xff\xfe"), "env_profile is not valid UTF-8"),
    ("architecture", "x" * 70_000, "more than the 65,536"),
    ("architecture", "not json", "architecture attribute is not JSON"),
    ("architecture", "[" * 50_000, "architecture attribute is not JSON"),
    ("architecture", '{"name": "mlp"}', "not a deepga export"),
])
def test_attributes_of_the_wrong_type_are_refused(good, tmp_path, name, value, rule):
    def edit(f):
        f.attrs[name] = value

    refused(crafted(good, tmp_path, edit), WeightsLayoutError, rule)


def test_a_missing_attribute_is_refused(good, tmp_path):
    refused(crafted(good, tmp_path, lambda f: f.attrs.__delitem__("env_id")), WeightsLayoutError,
            "root attribute(s) env_id missing")


def test_a_group_where_a_tensor_should_be_is_refused(good, tmp_path):
    def edit(f):
        del f[TENSOR]
        f.create_group(TENSOR)

    refused(crafted(good, tmp_path, edit), WeightsLayoutError, f"{TENSOR} is a group, not a dataset")


def test_a_missing_tensor_is_refused(good, tmp_path):
    refused(crafted(good, tmp_path, lambda f: f.__delitem__(TENSOR)), WeightsLayoutError, f"{TENSOR} is missing")


@pytest.mark.parametrize("dtype", ["<i4", "<f8", "<f2", "u1"])
def test_a_tensor_of_another_dtype_is_refused(good, tmp_path, dtype):
    def edit(f):
        data = f[TENSOR][()]
        del f[TENSOR]
        f[TENSOR] = data.astype(dtype)  # an int dataset used to be cast silently

    refused(crafted(good, tmp_path, edit), WeightsLayoutError, f"dataset {TENSOR} holds", "not float32")


def test_a_tensor_of_another_shape_is_refused(good, tmp_path):
    def edit(f):
        data = f[TENSOR][()]
        del f[TENSOR]
        f[TENSOR] = data.reshape(16, 8)

    refused(crafted(good, tmp_path, edit), WeightsLayoutError, "has shape (16, 8), but the architecture says (8, 16)")


def test_a_big_endian_float32_tensor_reads_exactly(good, tmp_path):
    def edit(f):
        data = f[TENSOR][()]
        del f[TENSOR]
        f[TENSOR] = data.astype(">f4")

    assert export.read_h5(crafted(good, tmp_path, edit)).attrs == export.read_h5(good).attrs


@pytest.mark.parametrize("which", ["mean", "std"])
def test_obs_norm_of_the_wrong_length_is_refused(good, tmp_path, which):
    def edit(f):
        del f[f"obs_norm/{which}"]
        f[f"obs_norm/{which}"] = np.ones(5)

    refused(crafted(good, tmp_path, edit), WeightsLayoutError, f"obs_norm/{which} has shape (5,)", "(8,)")


def test_an_obs_norm_std_of_zero_is_refused(good, tmp_path):
    def edit(f):
        f["obs_norm/std"][2] = 0.0

    refused(crafted(good, tmp_path, edit), WeightsLayoutError, "obs_norm/std has 1 value(s) <= 0")


def test_obs_norm_for_an_image_network_is_refused(good, tmp_path):
    def edit(f):
        arch = json.loads(f.attrs["architecture"])
        f.attrs["architecture"] = json.dumps(dict(arch, input=[2, 2, 2]))  # 8 values, but an image

    refused(crafted(good, tmp_path, edit), WeightsLayoutError, "normalises vector observations", "images (2, 2, 2)")


def test_half_an_obs_norm_is_refused(good, tmp_path):
    refused(crafted(good, tmp_path, lambda f: f.__delitem__("obs_norm/std")), WeightsLayoutError,
            "obs_norm/std is missing")


def test_a_never_written_tensor_is_refused(good, tmp_path):
    def edit(f):
        del f[TENSOR]
        f["fc"].create_dataset("w", shape=(8, 16), dtype="<f4")  # declared, no values ever stored

    refused(crafted(good, tmp_path, edit), WeightsLayoutError, f"dataset {TENSOR} was never fully written")


def test_a_small_file_declaring_a_huge_network_allocates_nothing(tmp_path, good):
    # 32768 x 32768 dense weights: 4 GiB of float32, declared in a file of a few KB.
    arch = {"name": "huge", "input": [32768], "layers": [{"kind": "dense", "units": 32768, "act": "linear"}],
            "output": "argmax", "init": "scaled", "std_hidden": 1.0, "std_out": 1.0}
    path = tmp_path / "huge.h5"
    with h5py.File(good, "r") as g, h5py.File(path, "w") as f:
        f.attrs.update({k: g.attrs[k] for k in g.attrs})
        f.attrs["architecture"] = json.dumps(arch)
        f.create_dataset("out/w", shape=(32768, 32768), dtype="<f4")
        f.create_dataset("out/b", shape=(32768,), dtype="<f4")
    assert path.stat().st_size < 20_000
    refused(path, WeightsLayoutError, "1,073,774,592 float32 parameters", "more than the file's")


def test_nan_weights_with_a_matching_checksum_are_refused(good, tmp_path):
    def edit(f):
        data = f[TENSOR][()]
        data[3, 4] = np.nan
        f[TENSOR][...] = data
        theta = np.concatenate([f[t][()].ravel() for t in ("fc/w", "fc/b", "out/w", "out/b")])
        f.attrs["params_sha256"] = export.params_sha256(theta)

    refused(crafted(good, tmp_path, edit), WeightsChecksumError, "1 of its 212 weights are inf or NaN")


def test_altered_weights_fail_the_checksum(good, tmp_path):
    def edit(f):
        f[TENSOR][0, 0] = 1.0

    refused(crafted(good, tmp_path, edit), WeightsChecksumError, "do not match their checksum")


@pytest.mark.parametrize("stride", [97, 13, 1009])
def test_a_file_with_every_nth_byte_flipped_is_one_line(good, tmp_path, stride):
    data = bytearray(good.read_bytes())
    for i in range(stride - 1, len(data), stride):  # the signature stays, so h5py parses the damage
        data[i] ^= 0xFF
    path = tmp_path / "flipped.h5"
    path.write_bytes(bytes(data))
    refused(path, WeightsFileError)


def test_single_byte_flips_anywhere_give_a_typed_error_or_the_same_weights(good, tmp_path):
    original = good.read_bytes()
    want = export.read_h5(good).attrs["params_sha256"]
    rng = np.random.default_rng(20)
    path = tmp_path / "one-flip.h5"
    for offset in rng.choice(np.arange(8, len(original)), size=150, replace=False):
        data = bytearray(original)
        data[offset] ^= 1 << int(rng.integers(8))
        path.write_bytes(bytes(data))
        try:
            w = export.read_h5(path)
        except WeightsFileError as e:
            assert str(e).startswith(f"{path}: ") and "\n" not in str(e)
        else:
            assert export.params_sha256(w.theta) == want  # a flip in unused or redundant bytes


def test_eval_prints_one_line_for_a_crafted_file(good, tmp_path, noise_cache):
    def edit(f):
        del f[TENSOR]
        f[TENSOR] = h5py.ExternalLink(str(tmp_path / "real.h5"), TENSOR)

    path = crafted(good, tmp_path, edit)
    r = CliRunner().invoke(cli, ["eval", str(path), "--episodes", "1", "--cache-dir", str(noise_cache)])
    assert_one_error_line(r, str(path), "external link")
