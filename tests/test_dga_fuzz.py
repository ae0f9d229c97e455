"""The .dga reader fails only with DgaError subclasses, whatever the bytes (formats/dga.md, "Reader errors").

Exhaustive over the golden files (a few hundred bytes each): every truncation,
every single-bit flip as it is (the checksum catches it), and every flip with
the checksum recomputed, so that the damage reaches the header and body
parsers. Then hypothesis: random bytes, random edits, and random JSON put
anywhere into a golden header.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from deepga_cli.errors import DgaChecksumError, DgaError, DgaTruncatedError
from deepga_cli.genome import dga
from deepga_cli.genome.decode import decode
from deepga_cli.genome import encoding
from deepga_cli.genome.encoding import D1, rice_decode
from deepga_cli.genome.noise import NoiseSpec, NoiseTable

VECTORS = Path(__file__).resolve().parents[1] / "formats" / "vectors"
GOLDEN = {p.name: p.read_bytes() for p in sorted(VECTORS.glob("*.dga"))}
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="session")
def table(tmp_path_factory):
    return NoiseTable.open(NoiseSpec(length=1 << 23), cache_dir=tmp_path_factory.getbasetemp() / "deepga-cache")


def parse(data: bytes):
    """The parsed file, or None for a DgaError; any other exception fails the test."""
    try:
        return dga.loads(data)
    except DgaError:
        return None


def rechecksum(body: bytes) -> bytes:
    return body + hashlib.sha256(body).digest()


def flip(data: bytes, bit: int) -> bytes:
    b = bytearray(data)
    b[bit // 8] ^= 1 << (bit % 8)
    return bytes(b)


def test_golden_files_are_small():
    assert 16 >= len(GOLDEN) >= 15  # the exhaustive tests below cost ~ the total size, squared per file
    assert all(len(d) < 1100 for d in GOLDEN.values())


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_every_truncation_is_truncated_or_checksum(name):
    data = GOLDEN[name]
    for n in range(len(data)):
        with pytest.raises(DgaError) as e:
            dga.loads(data[:n])
        assert type(e.value) in (DgaTruncatedError, DgaChecksumError), (n, type(e.value))


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_every_bit_flip_is_a_dga_error(name):
    data = GOLDEN[name]
    for bit in range(len(data) * 8):
        with pytest.raises(DgaError):
            dga.loads(flip(data, bit))


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_every_bit_flip_past_the_checksum_is_a_dga_error_or_a_valid_file(name):
    content = GOLDEN[name][:-32]
    parsed = 0
    for bit in range(len(content) * 8):
        if parse(rechecksum(flip(content, bit))) is not None:
            parsed += 1  # e.g. a flipped seed or meta digit: still a valid file
    assert parsed < len(content) * 8


@pytest.mark.parametrize("name", ["genome-mlp-5mut.dga", "genome-mlp-derived.dga"])
def test_accepted_flips_still_decode_or_fail_cleanly(table, name):
    content = GOLDEN[name][:-32]
    for bit in range(len(content) * 8):
        obj = parse(rechecksum(flip(content, bit)))
        if obj is not None and obj.arch.n_params <= len(table):
            try:
                decode(obj.genome, obj.arch, table)
            except DgaError:
                pass


@FUZZ
@given(st.binary(max_size=600))
def test_random_bytes(data):
    assert parse(data) is None or data[:8] == dga.MAGIC


@FUZZ
@given(st.sampled_from([1, 2]), st.integers(0, 3), st.binary(max_size=400))
def test_random_bytes_behind_a_valid_preamble_and_checksum(kind, flags, junk):
    pre = struct.pack("<8sHBBI", dga.MAGIC, 1, kind, flags, len(junk) // 2)
    parse(rechecksum(pre + junk))


@FUZZ
@given(st.binary(max_size=64), st.integers(0, 31), st.integers(0, 600))
def test_random_rice_streams(data, k, count):
    """A Rice stream decodes to exactly `count` indices below 2^32 - 1, or is one DgaBodyError."""
    try:
        values = rice_decode(data, k, count)
    except DgaError as e:
        assert type(e).__name__ == "DgaBodyError"
        return
    assert len(values) == count and all(0 <= v < 2**32 - 1 for v in values)


def _rice_reference(data: bytes, k: int, count: int) -> list[int] | None:
    """The spec's Rice rules bit by bit: `count` codes below 2^32 - 1, under 8 padding bits, all zero; else None."""
    bits = [(data[b // 8] >> (b % 8)) & 1 for b in range(len(data) * 8)]
    out, pos = [], 0
    for _ in range(count):
        q = 0
        while pos < len(bits) and bits[pos]:
            q, pos = q + 1, pos + 1
        if pos + 1 + k > len(bits):
            return None
        value = (q << k) | sum(bits[pos + 1 + i] << i for i in range(k))
        if value >= 2**32 - 1:
            return None
        out.append(value)
        pos += 1 + k
    return out if len(bits) - pos < 8 and not any(bits[pos:]) else None


@FUZZ
@given(st.integers(0, 300), st.integers(0, 2**32 - 1), st.integers(0, 12), st.integers(-2, 2),
       st.lists(st.integers(0, 10**6), max_size=3))
def test_rice_decode_agrees_with_the_rules_bit_by_bit(length, seed, k, count_change, flips):
    """Valid streams of up to 300 codes (several of the decoder's 32-code lanes), with the count or bits
    perturbed: the decoder returns what the bit-by-bit rules read, or a DgaBodyError where they fail."""
    rng = np.random.default_rng(seed)
    values = rng.integers(0, rng.choice([2, 40, 3000]), length).tolist()
    data = bytearray(encoding.rice_encode(values, k))
    for f in flips:
        if data:
            data[f % len(data)] ^= 1 << (f % 8)
    count = max(0, len(values) + count_change)
    expected = _rice_reference(bytes(data), k, count)
    try:
        got = rice_decode(bytes(data), k, count)
    except DgaError as e:
        assert type(e).__name__ == "DgaBodyError" and expected is None
        return
    assert got == expected


edits = st.lists(
    st.tuples(st.sampled_from(["set", "insert", "delete"]), st.integers(0, 2000), st.integers(0, 255)),
    min_size=1, max_size=8,
)


@FUZZ
@given(st.sampled_from(sorted(GOLDEN)), edits, st.booleans())
def test_random_edits_of_a_golden_file(name, changes, fix_checksum):
    b = bytearray(GOLDEN[name][:-32] if fix_checksum else GOLDEN[name])
    for op, pos, value in changes:
        pos %= len(b) + 1
        if op == "insert":
            b.insert(pos, value)
        elif op == "delete" and pos < len(b):
            del b[pos]
        elif pos < len(b):
            b[pos] = value
    data = rechecksum(bytes(b)) if fix_checksum else bytes(b)
    assert parse(data) is None or data == GOLDEN[name] or fix_checksum


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=False) | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _header_and_body(data: bytes):
    flags, hlen = data[11], struct.unpack_from("<I", data, 12)[0]
    raw = data[16 : 16 + hlen]
    if flags & 1:
        d = zlib.decompressobj(zdict=D1)  # D1 where the stream asks for it (compressed golden files)
        raw = d.decompress(raw) + d.flush()
    return json.loads(raw), data[16 + hlen : -32]


@FUZZ
@given(st.sampled_from(sorted(GOLDEN)), st.data(), json_values, st.booleans())
def test_random_json_anywhere_in_a_golden_header(table, name, draw, value, deflate):
    data = GOLDEN[name]
    header, body = _header_and_body(data)
    path = draw.draw(st.sampled_from(list(_paths(header))[1:]))
    target = header
    for key in path[:-1]:
        target = target[key]
    if draw.draw(st.booleans()) and isinstance(target, dict):
        target.pop(path[-1])  # a missing key
    else:
        target[path[-1]] = value
    raw = json.dumps(header).encode()
    raw = zlib.compress(raw) if deflate else raw
    obj = parse(rechecksum(struct.pack("<8sHBBI", dga.MAGIC, 1, data[10], int(deflate), len(raw)) + raw + body))
    if isinstance(obj, dga.GenomeFile) and obj.noise == table.identity and obj.arch.n_params <= 100_000:
        try:
            theta = decode(obj.genome, obj.arch, table)
            assert theta.dtype == np.float32
        except DgaError:
            pass


# --- schema fuzz: structured files with a correct checksum, so that every schema check runs -------
# (issue 20: 282,591 such files found untyped errors in the reshape and quadratic population reads;
# benchmarks/dga_fuzz.py runs the same generators for as long as you like)

# 600 cases per test in the suite (~10 s); benchmarks/dga_fuzz.py raises it through the environment.
SCHEMA_FUZZ = settings(max_examples=int(os.environ.get("DGA_FUZZ_EXAMPLES", "600")), deadline=None,
                       suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
HUGE = 2**40
dims = st.one_of(st.integers(0, 3), st.just(HUGE), st.integers(0, 2**70))
dtypes = st.sampled_from(["<u1", "<u4", "<u8", "<i8", "<f4", "<f8", "bits:1", "bits:7", "bits:28", "bits:32",
                          "bits:0", "bits:33", "bits:07", "<f2", "u4", 7])
declarations = st.lists(st.fixed_dictionaries({
    "name": st.sampled_from(["seeds", "children", "node_parent", "node_offset", "node_sigma", "members",
                             "node_child", "fitness", "obs_mean", "obs_std", "x"]),
    "dtype": dtypes,
    "shape": st.lists(dims, max_size=3) | st.lists(st.integers(0, 1), min_size=60, max_size=70),
}), max_size=6)


def _crafted(header: dict, body: bytes, kind: int, deflate: bool = False) -> bytes:
    raw = json.dumps(header).encode()
    raw = zlib.compress(raw) if deflate else raw
    return rechecksum(struct.pack("<8sHBBI", dga.MAGIC, 1, kind, int(deflate), len(raw)) + raw + body)


def _consume(obj, table):
    """Everything a caller may ask of a parsed file must work: every member, and decoding small nets."""
    genomes = [obj.genome] if isinstance(obj, dga.GenomeFile) else list(obj.genomes)
    for g in genomes[:3]:
        if obj.noise == table.identity and obj.arch.n_params <= 100_000:
            try:
                assert decode(g, obj.arch, table).dtype == np.float32
            except DgaError:
                pass


@SCHEMA_FUZZ
@given(st.sampled_from(sorted(GOLDEN)), declarations, st.binary(max_size=300), st.booleans())
def test_random_array_declarations_with_a_valid_checksum(table, name, arrays, body, deflate):
    header, _ = _header_and_body(GOLDEN[name])
    header["arrays"] = arrays
    if "sigmas" in header:
        header["sigmas"] = [[max(1, len(body) // 4), 0.01]] if len(body) > 8 else []
    obj = parse(_crafted(header, body, GOLDEN[name][10], deflate))
    if obj is not None:
        _consume(obj, table)


u4s = st.one_of(st.integers(0, 12), st.just(0xFFFFFFFF), st.integers(0, 2**32 - 1))


@SCHEMA_FUZZ
@given(st.integers(0, 12).flatmap(lambda n: st.tuples(
    st.lists(u4s, min_size=n, max_size=n), st.lists(u4s, min_size=n, max_size=n),
    st.lists(st.sampled_from([0.0, -0.0, 0.01, 1e30]), min_size=n, max_size=n),
    st.lists(st.integers(0, 14), max_size=8), st.none() | st.lists(u4s, min_size=n, max_size=n + 1))))
def test_random_population_forests_with_a_valid_checksum(table, forest):
    parent, offset, sigma, members, child = forest
    header, _ = _header_and_body(GOLDEN["population-mlp-derived.dga"])
    columns = [("node_parent", parent, "<u4"), ("node_offset", offset, "<u4"), ("node_sigma", sigma, "<f4"),
               ("members", members, "<u4")] + ([("node_child", child, "<u4")] if child is not None else [])
    header["arrays"] = [{"name": n, "dtype": dt, "shape": [len(v)]} for n, v, dt in columns]
    body = b"".join(np.asarray(v, dtype=dt).tobytes() for _, v, dt in columns)
    obj = parse(_crafted(header, body, 2))
    if obj is not None:
        _consume(obj, table)


@SCHEMA_FUZZ
@given(st.binary(max_size=40), st.integers(0, 33), st.lists(st.integers(-1, 400), max_size=3),
       st.sampled_from(["bits:23", "<u4", "bits:32"]))
def test_random_derived_genomes_with_a_valid_checksum(table, children, k, counts, seed_dtype):
    header, _ = _header_and_body(GOLDEN["genome-mlp-derived.dga"])
    seeds = np.asarray([12345], "<u4").tobytes() if seed_dtype == "<u4" else dga.pack_bits([12345], int(seed_dtype[5:]))
    header["arrays"] = [{"name": "seeds", "dtype": seed_dtype, "shape": [1]},
                        {"name": "children", "dtype": "<u1", "shape": [len(children)]}]
    header["derived"]["code"] = f"rice:{k}"
    header["sigmas"] = [[c, 0.002] for c in counts]
    obj = parse(_crafted(header, seeds + children, 1))
    if obj is not None:
        assert len(obj.genome.children) == sum(counts)
        _consume(obj, table)
