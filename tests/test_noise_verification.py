"""No weights from unverified table bytes (issue 20, points 3 and 7).

A byte flipped outside every block the old open-time probe hashed used to
pass: `decode` exited 0 with other weights, `eval` scored differently,
`compress` passed its own check, `resume` trained on the wrong table.  Now
every block is checked against its build-time digest the first time a
process reads it, so each of them stops with one line naming the table and
the command that rebuilds it.  Also here: non-finite decoded weights, tables
from an older deepga (no digests), the --max-table-gb limit and a genome
naming a table deepga cannot build.
"""

from __future__ import annotations

import dataclasses
import json
import pickle

import numpy as np
import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.envs import env_info, resolve_env
from deepga_cli.errors import (NoiseTableDamagedError, NoiseTableError, NoiseTableMismatchError,
                               NoiseTableTooLargeError, NonFiniteWeightsError)
from deepga_cli.genome import dga, noise as noise_mod, noise_digests
from deepga_cli.genome.decode import ParentCache, decode, decode_naive, decode_torch, mutate
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseIdentity, NoiseSpec, NoiseTable, generate, open_for, verify_file
from deepga_cli.policies.registry import mlp_small
from helpers import assert_one_error_line

SPEC = NoiseSpec(length=1 << 20)  # 4 MiB: four 1 MiB blocks; the old 64 probes of 4 KiB covered 6% of it
BLOCK = noise_mod.BLOCK_BYTES // 4  # floats per block
DAMAGED = 2  # the block the tests damage


@pytest.fixture
def cache(tmp_path):
    """A cache folder holding a freshly built SPEC table, free to damage."""
    folder = tmp_path / "cache"
    NoiseTable.open(SPEC, cache_dir=folder)
    return folder


def table_path(cache):
    return noise_mod.cache_path(SPEC, cache)


def fix(cache) -> str:
    return f"deepga noise build --seed 123 --length {SPEC.length} --cache-dir {cache} --force"


def flip_outside_the_probes(path, block=DAMAGED, value=None) -> int:
    """Flip a bit (or write float32 `value`) in `block` where no former probe looked; returns the float index."""
    probes = noise_digests.probe_offsets(path.stat().st_size)
    offset = block * noise_mod.BLOCK_BYTES + 12_345 * 4
    while any(p <= offset < p + noise_digests.PROBE_BYTES for p in probes):
        offset += noise_digests.PROBE_BYTES
    assert offset < (block + 1) * noise_mod.BLOCK_BYTES
    with open(path, "r+b") as f:
        f.seek(offset)
        old = f.read(4)
        f.seek(offset)
        f.write(np.float32(value).tobytes() if value is not None else bytes([old[0] ^ 0x04]) + old[1:])
    return offset // 4


def genome_file(table_identity, offsets, sigmas=None):
    """A HardMaze mlp-small genome whose noise windows start at `offsets`."""
    spec = resolve_env("HardMaze")
    info = env_info(spec)
    arch = mlp_small(info.obs_shape, info.n_outputs)
    sigmas = sigmas or (0.05,) * (len(offsets) - 1)
    genome = Genome(offsets[0], tuple(offsets[1:]), tuple(sigmas))
    return dga.GenomeFile(genome, table_identity, arch, {"id": spec.id, "profile": spec.profile})


def in_damaged_block(index):
    """Offsets whose windows cover float `index` (the damage) and ones far from it."""
    return [0, index - 100, 10]


# --- the library --------------------------------------------------------------------


def test_a_flip_outside_every_former_probe_is_refused_where_read(cache):
    index = flip_outside_the_probes(table_path(cache))
    table = NoiseTable.open(SPEC, cache_dir=cache)  # opening reads no value
    assert table.blocks_verified == (0, 4)
    clean = table.window(10, 1000)  # block 0: verified and returned
    assert np.array_equal(clean.view(np.uint32), generate(SPEC, 10, 1010).view(np.uint32))
    assert table.blocks_verified == (1, 4)
    lo = DAMAGED * noise_mod.BLOCK_BYTES
    with pytest.raises(NoiseTableDamagedError) as e:
        table.window(index - 5, 10)
    assert str(e.value) == (f"noise table {table_path(cache)}: bytes {lo:,} to {lo + noise_mod.BLOCK_BYTES:,} (block 2"
                            " of 4) do not match the digest recorded when the table was built: the file was altered or"
                            f" damaged; rebuild it with `{fix(cache)}`")
    with pytest.raises(NoiseTableDamagedError):  # still refused on a second try
        table.windows([0, index], 5)
    with pytest.raises(NoiseTableDamagedError):
        table.data
    assert table.window(3 * BLOCK, 100).size == 100  # the blocks after it are fine
    assert table.blocks_verified == (3, 4)


def test_every_decode_refuses_a_damaged_window(cache):
    index = flip_outside_the_probes(table_path(cache))
    table = NoiseTable.open(SPEC, cache_dir=cache)
    gf = genome_file(table.identity, in_damaged_block(index))
    for fn in (decode, decode_naive, decode_torch):
        with pytest.raises(NoiseTableDamagedError, match="block 2 of 4"):
            fn(gf.genome, gf.arch, table)
    with pytest.raises(NoiseTableDamagedError):
        mutate(np.zeros(gf.arch.n_params, np.float32), index - 100, 0.05, table)
    clean = genome_file(table.identity, [0, 10, 20])  # windows in block 0 decode as before
    fresh = NoiseTable.in_memory(SPEC)
    assert np.array_equal(decode(clean.genome, clean.arch, table).view(np.uint32),
                          decode_naive(clean.genome, clean.arch, fresh).view(np.uint32))


@pytest.mark.parametrize("value", [np.inf, -np.inf, np.nan])
def test_a_flip_making_inf_or_nan_is_refused_not_warned(cache, value):
    index = flip_outside_the_probes(table_path(cache), value=value)
    table = NoiseTable.open(SPEC, cache_dir=cache)
    gf = genome_file(table.identity, in_damaged_block(index))
    with pytest.raises(NoiseTableDamagedError, match="block 2 of 4"):
        decode(gf.genome, gf.arch, table)


def test_a_table_sent_to_another_process_is_verified_there(cache):
    table = NoiseTable.open(SPEC, cache_dir=cache)
    table.verify_blocks()
    flip_outside_the_probes(table_path(cache))  # after this process checked it (the map shows the change)
    received = pickle.loads(pickle.dumps(table))  # what a Ray actor gets from the object store
    assert received.blocks_verified == (0, 4) and received.identity == table.identity
    with pytest.raises(NoiseTableDamagedError, match="block 2 of 4"):
        received.data


def test_an_in_memory_table_is_trusted_and_verified_when_received():
    table = NoiseTable.in_memory(NoiseSpec(length=300_000))
    assert table.blocks_verified == (2, 2)
    received = pickle.loads(pickle.dumps(table))
    assert received.blocks_verified == (0, 2)
    assert np.array_equal(received.data, table.data) and received.blocks_verified == (2, 2)


def test_huge_sigmas_give_one_error_not_inf_weights(cache):
    table = NoiseTable.open(SPEC, cache_dir=cache)
    gf = genome_file(table.identity, [0, 10, 20], sigmas=(3e38, 3e38))  # finite float32 sigmas that overflow
    for fn in (decode, decode_naive, decode_torch):
        with pytest.raises(NonFiniteWeightsError, match=r"inf or NaN .*largest \|sigma\| 3e\+38\) overflow float32"):
            fn(gf.genome, gf.arch, table)
    cache_ = ParentCache(gf.arch, table)
    parent = Genome(0, (10,), (1e37,))
    cache_.keep_only([parent])  # finite: |noise| < 7, so one step of 1e37 stays below float32's maximum
    with pytest.raises(NonFiniteWeightsError):
        cache_.get(parent.child(20, 3e38))


# --- the commands -------------------------------------------------------------------


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture
def damaged_genome(cache, tmp_path):
    """(genome file reading the damaged block, cache) after a flip outside every former probe."""
    index = flip_outside_the_probes(table_path(cache))
    identity = NoiseTable.open(SPEC, cache_dir=cache).identity
    path = tmp_path / "g.dga"
    dga.write(path, genome_file(identity, in_damaged_block(index)))
    return path, cache


def test_decode_compress_and_eval_refuse_a_damaged_table(damaged_genome, tmp_path):
    path, cache = damaged_genome
    table = table_path(cache)
    assert_one_error_line(run("decode", path, "-o", tmp_path / "w.h5", "--cache-dir", cache), str(table),
                          "block 2 of 4", fix(cache))
    assert not (tmp_path / "w.h5").exists()
    assert_one_error_line(run("compress", path, "-o", tmp_path / "c.dga", "--cache-dir", cache), str(table), fix(cache))
    assert not (tmp_path / "c.dga").exists()
    r = run("eval", path, "--episodes", 1, "--workers", 1, "--max-frames", 20, "--cache-dir", cache)
    assert_one_error_line(r, str(table), "block 2 of 4", fix(cache))


def train_args(folder, cache):
    return ["train", "--env", "HardMaze", "--arch", "mlp-small", "--population", 6, "--truncation", 3,
            "--elite-candidates", 1, "--elite-episodes", 1, "--generations", 2, "--max-episode-frames", 30,
            "--noise-length", SPEC.length, "--seed", 5, "--workers", 1, "--slots", 4, "--quiet",
            "--out", folder, "--cache-dir", cache]


def damage_every_block(path):
    for block in range(4):
        flip_outside_the_probes(path, block)


def test_train_refuses_a_damaged_table(cache, tmp_path):
    damage_every_block(table_path(cache))
    assert_one_error_line(run(*train_args(tmp_path / "run", cache)), str(table_path(cache)), fix(cache))


def test_resume_refuses_a_table_damaged_since(cache, tmp_path):
    folder = tmp_path / "run"
    r = run(*train_args(folder, cache))
    assert r.exit_code == 0, r.output
    damage_every_block(table_path(cache))
    r = run("resume", folder, "--generations", 3, "--workers", 2, "--cache-dir", cache)  # in worker processes
    assert_one_error_line(r, str(table_path(cache)), fix(cache))


def test_decode_names_the_genome_whose_weights_overflow(cache, tmp_path):
    identity = NoiseTable.open(SPEC, cache_dir=cache).identity
    path = tmp_path / "huge-sigma.dga"
    dga.write(path, genome_file(identity, [0, 10, 20], sigmas=(3e38, 3e38)))
    assert_one_error_line(run("decode", path, "-o", tmp_path / "w.h5", "--cache-dir", cache), str(path),
                          "overflow float32")
    assert_one_error_line(run("compress", path, "-o", tmp_path / "c.dga", "--cache-dir", cache), str(path),
                          "overflow float32")


# --- tables from an older deepga ----------------------------------------------------


def make_legacy(cache):
    meta_path = table_path(cache).with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    digests = meta.pop("block_digests")
    del meta["block_hash"], meta["block_bytes"]
    meta_path.write_text(json.dumps(meta))
    return digests


def test_a_table_without_digests_is_one_line_until_verify_adds_them(cache):
    digests = make_legacy(cache)
    with pytest.raises(NoiseTableError) as e:
        NoiseTable.open(SPEC, cache_dir=cache)
    assert "built by an older deepga, without the block digests" in str(e.value)
    assert f"`deepga noise verify --seed 123 --length {SPEC.length} --cache-dir {cache}`" in str(e.value)
    r = run("noise", "verify", "--length", SPEC.length, "--cache-dir", cache)
    assert r.exit_code == 0 and "wrote its block digests" in r.stdout, r.output
    assert json.loads(table_path(cache).with_suffix(".json").read_text())["block_digests"] == digests
    assert NoiseTable.open(SPEC, cache_dir=cache).verify_blocks() == 4
    assert verify_file(table_path(cache)) == (NoiseTable.in_memory(SPEC).identity, False)  # nothing left to write


def test_verify_adds_no_digests_to_a_damaged_table(cache):
    make_legacy(cache)
    flip_outside_the_probes(table_path(cache))
    assert_one_error_line(run("noise", "verify", "--length", SPEC.length, "--cache-dir", cache), "SHA-256 is",
                          fix(cache))
    assert "block_digests" not in json.loads(table_path(cache).with_suffix(".json").read_text())


@pytest.mark.parametrize("change", [
    {"block_hash": "md5"}, {"block_bytes": 1000}, {"block_bytes": True}, {"block_digests": ["00" * 16] * 3},
    {"block_digests": ["zz" * 16] * 4}, {"block_digests": "00"},
])
def test_malformed_digests_are_refused(cache, change):
    meta_path = table_path(cache).with_suffix(".json")
    meta_path.write_text(json.dumps(dict(json.loads(meta_path.read_text()), **change)))
    with pytest.raises(NoiseTableError, match="block digests in .* are malformed; rebuild it with"):
        NoiseTable.open_file(table_path(cache))


# --- point 7: which tables deepga builds on its own ---------------------------------


def test_a_table_over_the_size_limit_is_not_built(tmp_path):
    too_big = NoiseIdentity(noise_mod.GENERATOR, 123, 600_000_000, "0" * 64)  # 2.4 GB, over the default 2
    with pytest.raises(NoiseTableTooLargeError, match=r"2\.4 GB, larger than --max-table-gb 2, .* `deepga noise build"
                                                      r" --seed 123 --length 600000000 --cache-dir "):
        open_for(too_big, cache_dir=tmp_path)
    assert not list(tmp_path.rglob("*"))


def test_max_table_gb_is_the_limit_of_decode(tmp_path):
    identity = NoiseTable.in_memory(SPEC).identity
    path = tmp_path / "g.dga"
    dga.write(path, genome_file(identity, [0, 10, 20]))
    cache = tmp_path / "cache"
    args = ("decode", path, "-o", tmp_path / "w.h5", "--cache-dir", cache)
    assert_one_error_line(run(*args, "--max-table-gb", 0.004), "larger than --max-table-gb 0.004",
                          f"`deepga noise build --seed 123 --length {SPEC.length} --cache-dir {cache}`")
    assert not cache.exists() or not list(cache.rglob("*.f32"))
    r = run(*args, "--max-table-gb", 0.005)  # 4.2 MB: built on first use
    assert r.exit_code == 0, r.output
    assert table_path(cache).exists()


def test_a_genome_naming_an_unknown_table_keeps_nothing(tmp_path):
    # The genome named seed 999 and 20M values; the same path at 100k values.
    unknown = NoiseIdentity(noise_mod.GENERATOR, 999, 100_000, "ab" * 32)
    with pytest.raises(NoiseTableMismatchError, match=r"names noise table randn\(seed=999, n=100,000\) sha256:abab.*"
                                                      "deepga cannot build, so none was kept"):
        open_for(unknown, cache_dir=tmp_path)
    assert not [p for p in tmp_path.rglob("*") if p.is_file()]
    path = tmp_path / "g.dga"
    gf = genome_file(NoiseTable.in_memory(SPEC).identity, [0, 10, 20])
    dga.write(path, dataclasses.replace(gf, noise=unknown, genome=Genome(0, (10,), (0.05,))))
    r = run("decode", path, "-o", tmp_path / "w.h5", "--cache-dir", tmp_path / "c")
    lines = r.stderr.splitlines()  # the build's progress, then the error
    assert r.exit_code == 1 and all(line.startswith("building noise table: ") for line in lines[:-1])
    assert lines[-1].startswith("deepga: error: the genome names noise table") and "none was kept" in lines[-1]
    assert not [p for p in (tmp_path / "c").rglob("*") if p.is_file()]


def test_resume_builds_the_table_its_folder_names_only_up_to_the_limit(cache, tmp_path):
    """A run folder is a file read from disk: resume in a fresh cache builds its table only up to --max-table-gb."""
    folder = tmp_path / "run"
    assert run(*train_args(folder, cache)).exit_code == 0
    fresh = tmp_path / "fresh"
    args = ("resume", folder, "--generations", 3, "--workers", 1, "--cache-dir", fresh)
    assert_one_error_line(run(*args, "--max-table-gb", 0.004), f"the run in {folder} names noise table",
                          "larger than --max-table-gb 0.004", f"`deepga noise build --seed 123 --length {SPEC.length}")
    assert not fresh.exists() or not [p for p in fresh.rglob("*") if p.is_file()]
    r = run(*args, "--max-table-gb", 0.005)  # 4.2 MB: built, then the run goes on
    assert r.exit_code == 0, r.output
    assert table_path(fresh).exists() and "generation 3" in r.output


def test_resume_keeps_no_table_but_the_one_its_folder_names(cache, tmp_path):
    """config.json's recorded table identity is checked: an edited SHA-256 keeps nothing, an edited length is one line."""
    folder = tmp_path / "run"
    assert run(*train_args(folder, cache)).exit_code == 0
    doc = json.loads((folder / "config.json").read_text())
    fresh = tmp_path / "fresh"
    (folder / "config.json").write_text(json.dumps({**doc, "noise": {**doc["noise"], "sha256": "ab" * 32}}))
    r = run("resume", folder, "--generations", 3, "--cache-dir", fresh)
    assert r.exit_code == 1 and r.stderr.splitlines()[-1].startswith(f"deepga: error: the run in {folder} names noise")
    assert "none was kept; restore the files that name it" in r.stderr
    assert not [p for p in fresh.rglob("*") if p.is_file()]
    from deepga_cli.engine import run as run_mod
    from deepga_cli.engine.config import RunOptions

    with pytest.raises(NoiseTableMismatchError, match="none was kept"):  # no size limit is no identity waiver
        run_mod.resume(folder, generations=3, options=RunOptions(workers=1, slots=4), cache_dir=fresh, max_table_gb=None)
    assert not [p for p in fresh.rglob("*") if p.is_file()]
    (folder / "config.json").write_text(json.dumps({**doc, "noise": {**doc["noise"], "length": 10**9}}))
    assert_one_error_line(run("resume", folder, "--generations", 3, "--cache-dir", fresh),
                          f"{folder}/config.json names noise table randn(seed=123, n=1,000,000,000)", "it was edited")
