"""The shared noise table: published values, prefix property, identity, and every way a cache goes bad."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import xxhash

from deepga_cli.errors import NoiseTableDamagedError, NoiseTableError, NoiseTableMismatchError
from deepga_cli.genome import noise as noise_mod
from deepga_cli.genome import noise_digests
from deepga_cli.genome.noise import NoiseIdentity, NoiseSpec, NoiseTable, generate, open_for

PREFIX = NoiseSpec(length=1 << 23)
# docs/published-genomes.md, "Noise table": float32 values of RandomState(123).randn.
PUBLISHED_HEAD = ["-1.0856307", "0.99734545", "0.2829785", "-1.5062947", "-0.5786002"]
PUBLISHED_FAR = {123456789: "-0.11581763", 157822315: "-1.2947712", 249999999: "2.3304408"}
# SHA-256 of the 2^23 prefix (little-endian float32), also in formats/vectors/vectors.json.
PREFIX_SHA256 = "24220fe012fa2445710ee157276667e5f564872137ec6132c57cdfcaebb4faba"
SMALL = 300_000  # floats: 1.2 MB, larger than the 64 probe blocks cover, so some bytes lie outside them


@pytest.fixture(scope="session")
def table(tmp_path_factory):
    return NoiseTable.open(PREFIX, cache_dir=tmp_path_factory.getbasetemp() / "deepga-cache")


@pytest.fixture
def small(tmp_path):
    """A freshly built small table in its own cache folder, free to damage."""
    t = NoiseTable.open(NoiseSpec(length=SMALL), cache_dir=tmp_path)
    return t.path


def _paper_table():
    try:
        return NoiseTable.open(NoiseSpec(), build_missing=False)
    except NoiseTableError:
        pytest.skip("the paper's 250M table is not built in the cache (deepga noise build)")


def test_prefix_values_match_the_published_table(table):
    expected = np.array([np.float32(v) for v in PUBLISHED_HEAD], dtype=np.float32)
    assert table.data[:5].view(np.uint32).tolist() == expected.view(np.uint32).tolist()


def test_far_values_of_the_paper_table():
    t = _paper_table()
    for index, value in PUBLISHED_FAR.items():
        assert t.data[index] == np.float32(value), index
    assert len(t) == 250_000_000


def test_prefix_table_is_the_head_of_the_paper_table(table):
    t = _paper_table()
    assert np.array_equal(table.data.view(np.uint32), t.data[: len(table)].view(np.uint32))


def test_shorter_table_is_a_prefix_of_a_longer_one(table):
    for n in (1, 999, 65_537):
        short = NoiseTable.in_memory(NoiseSpec(length=n))
        assert np.array_equal(short.data.view(np.uint32), table.data[:n].view(np.uint32))
    assert np.array_equal(generate(PREFIX, 1_000_000, 1_000_123), table.data[1_000_000:1_000_123])


def test_building_in_odd_chunks_gives_the_same_stream(tmp_path, monkeypatch, table):
    # randn caches the second value of each Box-Muller pair; odd chunk sizes cross a pair.
    monkeypatch.setattr(noise_mod, "CHUNK", 1001)
    monkeypatch.setattr(noise_mod, "BLOCK_BYTES", 4096)  # blocks that chunks cross at odd places too
    t = NoiseTable.open(NoiseSpec(length=50_000), cache_dir=tmp_path)
    assert np.array_equal(t.data.view(np.uint32), table.data[:50_000].view(np.uint32))
    digests = json.loads(t.path.with_suffix(".json").read_text())["block_digests"]
    assert b"".join(map(bytes.fromhex, digests)) == noise_mod.block_digests(table.data[:50_000], 4096)
    assert len(digests) == 49 and t.blocks_verified == (49, 49)


def test_identity_and_sha256_are_stable(table, tmp_path_factory):
    assert table.identity == NoiseIdentity(noise_mod.GENERATOR, 123, 1 << 23, PREFIX_SHA256)
    assert table.verify() == PREFIX_SHA256
    assert NoiseTable.in_memory(PREFIX).identity == table.identity
    again = NoiseTable.open(PREFIX, cache_dir=tmp_path_factory.getbasetemp() / "deepga-cache", build_missing=False)
    assert again.identity == table.identity
    assert table.identity.spec == PREFIX
    assert NoiseIdentity.from_json(table.identity.to_json()) == table.identity
    assert not table.data.flags.writeable


def test_identity_file_records_identity_probes_and_block_digests(small):
    meta = json.loads(small.with_suffix(".json").read_text())
    assert set(meta) == {"generator", "seed", "length", "sha256", "probe_sha256", "block_hash", "block_bytes",
                         "block_digests"}
    assert meta["length"] == SMALL and meta["block_hash"] == "xxh3_128" and meta["block_bytes"] == 1 << 20
    raw = small.read_bytes()
    assert meta["block_digests"] == [xxhash.xxh3_128_hexdigest(raw[i : i + (1 << 20)]) for i in range(0, len(raw), 1 << 20)]
    assert len(meta["block_digests"]) == 2  # 1.2 MB: one full block and a partial one


def test_truncated_cache_file_is_refused(small):
    with open(small, "r+b") as f:
        f.truncate(SMALL * 4 - 4)
    with pytest.raises(NoiseTableError, match=r"must be 1,200,000 bytes .* but is 1,199,996 \(truncated or altered\)"):
        NoiseTable.open_file(small)


def test_byte_altered_inside_a_probe_block_is_refused_when_read(small):
    offset = noise_digests.probe_offsets(SMALL * 4)[5] + 100
    _flip(small, offset)
    t = NoiseTable.open_file(small)
    with pytest.raises(NoiseTableDamagedError, match=r"bytes 0 to 1,048,576 \(block 0 of 2\) do not match the digest"):
        t.window(offset // 4, 1)


def test_missing_identity_file_is_refused(small):
    small.with_suffix(".json").unlink()
    with pytest.raises(NoiseTableError, match=r"identity file .* is missing; rebuild it with `deepga noise build --force`"):
        NoiseTable.open_file(small)


def test_unreadable_identity_file_is_refused(small):
    small.with_suffix(".json").write_text("{not json")
    with pytest.raises(NoiseTableError, match="unreadable"):
        NoiseTable.open_file(small)


def test_table_with_the_wrong_identity_is_refused(small, tmp_path):
    # A table moved under another spec's name: its identity file says what it really is.
    other = NoiseSpec(length=SMALL, seed=124)
    dest = small.parent / other.filename
    shutil.copy(small, dest)
    shutil.copy(small.with_suffix(".json"), dest.with_suffix(".json"))
    with pytest.raises(NoiseTableError, match=r"holds randn\(seed=123, n=300,000\).*not NoiseSpec\(.*seed=124"):
        NoiseTable.open(other, cache_dir=tmp_path)


def test_genome_naming_another_table_is_refused(small, table):
    with pytest.raises(NoiseTableMismatchError, match=r"made with noise table randn\(seed=123, n=8,388,608\)"):
        open_for(table.identity, noise_file=small)
    t = NoiseTable.open_file(small)
    with pytest.raises(NoiseTableMismatchError):
        t.require(NoiseIdentity(t.identity.generator, 123, SMALL, "0" * 64))
    t.require(t.identity)


def test_missing_table_is_not_built_when_told_not_to(tmp_path):
    with pytest.raises(NoiseTableError, match="is not built; build it with `deepga noise build --seed 123 --length 1000 --cache-dir "):
        NoiseTable.open(NoiseSpec(length=1000), cache_dir=tmp_path, build_missing=False)


def test_verify_detects_a_byte_flip_outside_the_probes(small):
    probes = noise_digests.probe_offsets(SMALL * 4)
    offset = probes[10] + noise_digests.PROBE_BYTES + 7
    assert all(not (p <= offset < p + noise_digests.PROBE_BYTES) for p in probes)
    _flip(small, offset)
    t = NoiseTable.open_file(small)  # the cheap checks pass ...
    with pytest.raises(NoiseTableError, match=r"SHA-256 is [0-9a-f]{16}\.\.\. but its identity says"):
        t.verify()  # ... the full re-hash does not


def test_bad_specs_are_refused():
    with pytest.raises(NoiseTableError, match="generator"):
        NoiseSpec(generator="torch.randn")
    with pytest.raises(NoiseTableError, match="length"):
        NoiseSpec(length=0)
    with pytest.raises(NoiseTableError, match="seed"):
        NoiseSpec(seed=-1)


def _flip(path, offset):
    with open(path, "r+b") as f:
        f.seek(offset)
        b = f.read(1)
        f.seek(offset)
        f.write(bytes([b[0] ^ 0x10]))
