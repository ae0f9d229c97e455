"""`deepga decode`, `info`, `compress` and `noise build|info|verify` through click's CliRunner on the golden vectors."""

from __future__ import annotations

import importlib
import json
import shutil
import sys
import types
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from deepga_cli.genome import noise_digests
from deepga_cli.genome.noise import NoiseSpec, NoiseTable
from helpers import assert_one_error_line

VECTORS = Path(__file__).resolve().parents[1] / "formats" / "vectors"
GOLDEN = json.loads((VECTORS / "vectors.json").read_text())["files"]
GENOMES = sorted(n for n, r in GOLDEN.items() if r["kind"] == "genome")


def _load_cli():
    """The real `deepga` group; if the training commands do not import right now, without them."""
    try:
        from deepga_cli.cli.main import cli

        return cli
    except Exception:  # train_cmds (or what it imports) is broken mid-edit: not what these tests test
        pass
    stub = types.ModuleType("deepga_cli.cli.train_cmds")
    stub.COMMANDS = []
    sys.modules["deepga_cli.cli.train_cmds"] = stub
    try:
        return importlib.import_module("deepga_cli.cli.main").cli
    finally:  # leave no trace for other tests: they import the real modules afresh
        del sys.modules["deepga_cli.cli.train_cmds"]
        sys.modules.pop("deepga_cli.cli.main", None)
        import deepga_cli.cli as pkg

        if getattr(pkg, "train_cmds", None) is stub:
            delattr(pkg, "train_cmds")


cli = _load_cli()


@pytest.fixture(scope="session")
def cache(tmp_path_factory):
    base = tmp_path_factory.getbasetemp() / "deepga-cache"
    NoiseTable.open(NoiseSpec(length=1 << 23), cache_dir=base)
    return base


@pytest.fixture
def run(tmp_path):
    runner = CliRunner()

    def invoke(*args):
        return runner.invoke(cli, [str(a) for a in args], env={"DEEPGA_CACHE_DIR": str(tmp_path / "no-cache")})

    return invoke


# --- decode ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", GENOMES)
def test_decode_prints_and_writes_the_golden_params_sha256(run, cache, tmp_path, name):
    out = tmp_path / "w.h5"
    r = run("decode", VECTORS / name, "-o", out, "--cache-dir", cache)
    assert r.exit_code == 0, r.output
    assert f"params_sha256 {GOLDEN[name]['params_sha256']}" in r.stdout
    assert f"{GOLDEN[name]['n_mutations']} mutations, {GOLDEN[name]['n_params']:,} parameters" in r.stdout
    with h5py.File(out, "r") as f:
        assert f.attrs["params_sha256"] == GOLDEN[name]["params_sha256"]
        assert f.attrs["file_sha256"] == GOLDEN[name]["sha256"]
    assert r.stderr == ""


def test_decode_to_npz_with_an_explicit_table_file(run, cache, tmp_path):
    name = "genome-mlp-5mut.dga"
    table_file = cache / "noise" / NoiseSpec(length=1 << 23).filename
    out = tmp_path / "w.npz"
    r = run("decode", VECTORS / name, "-o", out, "--noise-file", table_file, "--quiet")
    assert r.exit_code == 0, r.output
    assert r.stdout == ""
    with np.load(out) as z:
        assert json.loads(z["__attributes__"].tobytes())["params_sha256"] == GOLDEN[name]["params_sha256"]


def test_decode_builds_a_missing_table(run, tmp_path):
    fresh = tmp_path / "fresh-cache"
    r = run("decode", VECTORS / "genome-mlp-init.dga", "-o", tmp_path / "w.h5", "--cache-dir", fresh)
    assert r.exit_code == 0, r.output
    assert "building noise table: 100%" in r.stderr
    assert GOLDEN["genome-mlp-init.dga"]["params_sha256"] in r.stdout


# --- info -----------------------------------------------------------------------------


def test_info_json_of_a_genome(run):
    name = "genome-mlp-5mut.dga"
    r = run("info", VECTORS / name, "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    rec = GOLDEN[name]
    assert {"file", "file_bytes", "file_sha256", "format_version", "kind", "noise", "arch", "arch_name", "n_params",
            "tensors", "env", "meta", "obs_norm", "genome_sha256", "init_offset", "n_mutations", "sigmas",
            "compression_ratio"} <= set(s)
    assert (s["kind"], s["n_mutations"], s["n_params"], s["file_bytes"]) == ("genome", 5, rec["n_params"], rec["bytes"])
    assert s["file_sha256"] == rec["sha256"] and s["obs_norm"] is True
    assert s["compression_ratio"] == pytest.approx(rec["n_params"] * 4 / rec["bytes"])
    assert s["sigmas"] == [[3, pytest.approx(0.005)], [2, pytest.approx(0.002)]]
    assert s["tensors"] == {"fc/w": [8, 16], "fc/b": [16], "out/w": [16, 4], "out/b": [4]}
    assert s["init_offset"] == 4_194_301 and s["meta"]["generation"] == 5


def test_info_json_of_the_atari_genome_shows_the_compression(run):
    s = json.loads(run("info", VECTORS / "genome-atari-large-3mut.dga", "--json").stdout)
    assert s["n_params"] == 4_052_658 and s["compression_ratio"] > 10_000


def test_info_json_of_a_population(run):
    r = run("info", VECTORS / "population-mlp.dga", "--json")
    s = json.loads(r.stdout)
    assert s["kind"] == "population" and s["n_members"] == GOLDEN["population-mlp.dga"]["n_members"]
    assert s["n_mutations_max"] == 3 and s["state_keys"] == ["generation", "rng"]


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_info_text(run, name):
    r = run("info", VECTORS / name)
    assert r.exit_code == 0, r.output
    assert ".dga v1" in r.stdout and ("compression" in r.stdout) == (name != "population-empty.dga")


def test_info_text_of_a_file_larger_than_its_weights(run, tmp_path):
    """A long genome of a small net is larger than its weights: the ratio keeps two digits, not "0x"."""
    from deepga_cli.genome import dga
    from deepga_cli.genome.genome import Genome

    src = dga.read_genome(VECTORS / "genome-mlp-5mut.dga")
    long = dga.GenomeFile(Genome(src.genome.init, tuple(range(3_000)), (0.002,) * 3_000), src.noise, src.arch, src.env)
    dga.write(tmp_path / "long.dga", long)
    line = [x for x in run("info", tmp_path / "long.dga").stdout.splitlines() if "compression" in x][0]
    ratio = json.loads(run("info", tmp_path / "long.dga", "--json").stdout)["compression_ratio"]
    assert ratio < 1 and line.split()[1] == f"{ratio:.2g}x", line


def test_info_of_a_derived_genome(run):
    s = json.loads(run("info", VECTORS / "genome-mlp-derived.dga", "--json").stdout)
    assert s["derived"] is True and s["child_index_max"] == 2_000 and s["n_mutations"] == 6
    assert "offsets derived from child indices 0..2,000" in run("info", VECTORS / "genome-mlp-derived.dga").stdout
    s = json.loads(run("info", VECTORS / "genome-mlp-5mut.dga", "--json").stdout)
    assert s["derived"] is False and s["child_index_max"] is None


# --- compress -------------------------------------------------------------------------


@pytest.mark.parametrize("name", GENOMES)
def test_compress_every_golden_genome(run, cache, tmp_path, name):
    out = tmp_path / "min.dga"
    r = run("compress", VECTORS / name, "-o", out, "--cache-dir", cache, "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    rec = GOLDEN[name]
    assert s["params_sha256"] == rec["params_sha256"] and s["output_bytes"] == out.stat().st_size
    assert s["input_bytes"] == rec["bytes"] and s["output_bytes"] <= rec["bytes"]
    assert s["ratio"] == pytest.approx(4 * rec["n_params"] / s["output_bytes"])
    assert s["n_mutations"] == rec["n_mutations"] and s["derived"] == ("derived" in name)
    r = run("decode", out, "-o", tmp_path / "w.h5", "--cache-dir", cache)  # decode reads the compact form
    assert r.exit_code == 0 and f"params_sha256 {rec['params_sha256']}" in r.stdout
    assert json.loads(run("info", out, "--json").stdout)["compression_ratio"] == pytest.approx(s["ratio"])
    if "compressed" in name:  # already the smallest form: compressing again gives the same bytes
        assert out.read_bytes() == (VECTORS / name).read_bytes()


def test_compress_text_in_place_and_strip_meta(run, cache, tmp_path):
    p = tmp_path / "elite.dga"
    p.write_bytes((VECTORS / "genome-atari-large-3mut.dga").read_bytes())
    r = run("compress", p, "-o", p, "--strip-meta", "--cache-dir", cache)
    assert r.exit_code == 0, r.output
    n = p.stat().st_size
    assert f"891 bytes (18,194x) -> {p}: {n:,} bytes" in r.stdout and "float32 weights, header included" in r.stdout
    assert f"same params_sha256 {GOLDEN['genome-atari-large-3mut.dga']['params_sha256']}" in r.stdout
    assert n < 300 and json.loads(run("info", p, "--json").stdout)["meta"] == {}
    assert [q.name for q in tmp_path.iterdir()] == ["elite.dga"]  # temp file renamed, nothing left behind
    r = run("compress", VECTORS / "genome-mlp-5mut.dga", "-o", tmp_path / "q.dga", "--cache-dir", cache, "--quiet")
    assert r.exit_code == 0 and r.stdout == ""
    assert json.loads(run("info", tmp_path / "q.dga", "--json").stdout)["meta"]["run_id"] == "golden"


def test_compress_bad_input_is_one_line(run, cache, tmp_path):
    out = tmp_path / "min.dga"
    r = run("compress", VECTORS / "population-mlp.dga", "-o", out, "--cache-dir", cache)
    assert_one_error_line(r, "population checkpoint (kind 2), not a genome")
    other = NoiseTable.open(NoiseSpec(length=5000), cache_dir=tmp_path)
    r = run("compress", VECTORS / "genome-mlp-derived.dga", "-o", out, "--noise-file", other.path)
    assert_one_error_line(r, "made with noise table randn(seed=123, n=8,388,608)")
    p = _damaged(tmp_path, "genome-atari-large-derived-compressed.dga", lambda b: b[:-1])
    assert_one_error_line(run("compress", p, "-o", out, "--cache-dir", cache), str(p), "checksum does not match")
    r = run("compress", VECTORS / "genome-mlp-init.dga", "-o", tmp_path / "nope" / "x.dga", "--cache-dir", cache)
    assert_one_error_line(r, "no such folder")
    assert not out.exists()


# --- noise ----------------------------------------------------------------------------


def test_noise_build_info_verify(run, tmp_path):
    c = tmp_path / "c"
    r = run("noise", "build", "--length", 300_000, "--cache-dir", c)
    assert r.exit_code == 0, r.output
    expected = NoiseTable.in_memory(NoiseSpec(length=300_000)).identity
    assert f"sha256 {expected.sha256}" in r.stdout
    assert "already built" in run("noise", "build", "--length", 300_000, "--cache-dir", c).stdout
    r = run("noise", "info", "--length", 300_000, "--cache-dir", c, "--json")
    info = json.loads(r.stdout)
    assert info["sha256"] == expected.sha256 and info["bytes"] == 1_200_000 and info["seed"] == 123
    assert "sha256" in run("noise", "info", "--length", 300_000, "--cache-dir", c).stdout
    r = run("noise", "verify", "--length", 300_000, "--cache-dir", c)
    assert r.exit_code == 0 and f"OK, sha256 {expected.sha256}" in r.stdout
    assert info["fully_verified"] and info["blocks"] == info["blocks_verified"] == 2
    # a byte flipped where no probe looks: info, build and verify all see it (info and build used to say all was well)
    path = c / "noise" / NoiseSpec(length=300_000).filename
    offset = noise_digests.probe_offsets(1_200_000)[3] + noise_digests.PROBE_BYTES + 1
    data = bytearray(path.read_bytes())
    data[offset] ^= 1
    path.write_bytes(bytes(data))
    fix = f"deepga noise build --seed 123 --length 300000 --cache-dir {c} --force"
    for cmd in ("info", "build"):
        assert_one_error_line(run("noise", cmd, "--length", 300_000, "--cache-dir", c), str(path), "(block 0 of 2)", fix)
    r = run("noise", "info", "--length", 300_000, "--cache-dir", c, "--no-verify", "--json")
    assert r.exit_code == 0 and not json.loads(r.stdout)["fully_verified"]
    assert_one_error_line(run("noise", "verify", "--length", 300_000, "--cache-dir", c), "SHA-256 is", fix)
    r = run("noise", "build", "--length", 300_000, "--cache-dir", c, "--force")
    assert r.exit_code == 0 and run("noise", "verify", "--length", 300_000, "--cache-dir", c).exit_code == 0


def test_noise_info_of_a_table_not_built(run, tmp_path):
    assert_one_error_line(run("noise", "info", "--length", 1234, "--cache-dir", tmp_path), "is not built")


# --- bad input: one line, no traceback -------------------------------------------------


def _damaged(tmp_path, name, change) -> Path:
    data = bytearray((VECTORS / name).read_bytes())
    p = tmp_path / name
    p.write_bytes(bytes(change(data)))
    return p


def test_corrupt_file(run, cache, tmp_path):
    def corrupt(b):
        b[200] ^= 0x04
        return b

    p = _damaged(tmp_path, "genome-mlp-5mut.dga", corrupt)
    for args in (("decode", p, "-o", tmp_path / "w.h5", "--cache-dir", cache), ("info", p)):
        assert_one_error_line(run(*args), str(p), "SHA-256 checksum does not match")
    assert not (tmp_path / "w.h5").exists()


def test_truncated_file(run, cache, tmp_path):
    for keep in (10, 300):
        p = _damaged(tmp_path, "genome-mlp-init.dga", lambda b: b[:keep])
        assert_one_error_line(run("decode", p, "-o", tmp_path / "w.h5", "--cache-dir", cache), str(p))
    p = tmp_path / "empty.dga"
    p.write_bytes(b"")
    assert_one_error_line(run("info", p), "shorter than the 48-byte minimum")


def test_not_a_dga_file(run, tmp_path):
    p = tmp_path / "weights.h5"
    p.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(100))
    assert_one_error_line(run("info", p), "not a .dga file but an HDF5 file", "give the .dga genome")
    for name in ("weights.npz", "net.pt"):  # both zip archives
        (tmp_path / name).write_bytes(b"PK\x03\x04" + bytes(100))
        assert_one_error_line(run("decode", tmp_path / name, "-o", tmp_path / "w.h5"), "a zip archive (a .npz or .pt")
    p.write_bytes(b"GIF89a" + bytes(100))  # anything else: what it starts with
    assert_one_error_line(run("info", p), "not a .dga file: starts with b'GIF89a")


def test_wrong_noise_file(run, tmp_path):
    other = NoiseTable.open(NoiseSpec(length=5000), cache_dir=tmp_path)
    r = run("decode", VECTORS / "genome-mlp-init.dga", "-o", tmp_path / "w.h5", "--noise-file", other.path)
    assert_one_error_line(r, "made with noise table randn(seed=123, n=8,388,608)", "n=5,000")


def test_noise_file_without_identity(run, tmp_path):
    other = NoiseTable.open(NoiseSpec(length=5000), cache_dir=tmp_path)
    copy = tmp_path / "copy.f32"
    shutil.copy(other.path, copy)
    r = run("decode", VECTORS / "genome-mlp-init.dga", "-o", tmp_path / "w.h5", "--noise-file", copy)
    assert_one_error_line(r, "identity file", "is missing")


def test_population_file_given_to_decode(run, cache, tmp_path):
    r = run("decode", VECTORS / "population-mlp.dga", "-o", tmp_path / "w.h5", "--cache-dir", cache)
    assert_one_error_line(r, "population checkpoint (kind 2), not a genome")


def test_output_folder_missing(run, cache, tmp_path):
    for name in ("w.h5", "w.onnx", "w.pt"):
        r = run("decode", VECTORS / "genome-mlp-init.dga", "-o", tmp_path / "nope" / name, "--cache-dir", cache)
        assert_one_error_line(r, f"{tmp_path / 'nope'}: no such folder; create it")
        assert ".tmp" not in r.output  # the atomic write's temporary file is not the user's path


def test_help_and_info_do_not_load_torch():
    """`deepga --help` answers at once: torch (seconds to import) loads only for commands that play or train."""
    import subprocess

    code = ("import sys\nfrom click.testing import CliRunner\nfrom deepga_cli.cli.main import cli\n"
            "for args in (['--help'], ['train', '--help'], ['eval', '--help'], ['resume', '--help'], ['decode', '--help']):\n"
            "    assert CliRunner().invoke(cli, args).exit_code == 0, args\n"
            "print(sorted(m for m in ('torch', 'gymnasium', 'matplotlib') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
