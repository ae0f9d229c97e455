"""The .dga format v1 against formats/dga.md: golden bytes, round trips, and one error per defect."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from deepga_cli import errors
from deepga_cli.genome import derived, dga, encoding
from deepga_cli.genome.decode import decode, decode_naive
from deepga_cli.genome.export import params_sha256
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseIdentity, NoiseSpec, NoiseTable, open_for
from deepga_cli.policies.registry import atari_large, mlp

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "formats" / "vectors"
ARCH = mlp((8,), 3, hidden=(16,))
ENV = {"id": "LunarLander-v3", "profile": "deepga-v1"}


def _load_make_vectors():
    spec = importlib.util.spec_from_file_location("make_vectors", VECTORS / "make_vectors.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


make_vectors = _load_make_vectors()
GOLDEN = json.loads((VECTORS / "vectors.json").read_text())


@pytest.fixture(scope="session")
def table(tmp_path_factory):
    return NoiseTable.open(make_vectors.TABLE, cache_dir=tmp_path_factory.getbasetemp() / "deepga-cache")


@pytest.fixture(scope="module")
def noise(table):
    return table.identity


# --- crafting files byte by byte -------------------------------------------------------


def parts(data: bytes) -> tuple[dict, bytes, int, int]:
    """(header object, body bytes, kind, flags) of a valid file."""
    kind, flags, hlen = data[10], data[11], struct.unpack_from("<I", data, 12)[0]
    raw = data[16 : 16 + hlen]
    if flags & 1:
        raw = zlib.decompress(raw)
    return json.loads(raw), data[16 + hlen : -32], kind, flags


def spec_d1() -> bytes:
    """The dictionary D1 exactly as formats/dga.md prints it (the ```d1 block, lines joined by LF)."""
    text = (ROOT / "formats" / "dga.md").read_text()
    block = text.split("```d1\n", 1)[1].split("\n```", 1)[0]
    return block.encode("ascii")


def parts_d1(data: bytes) -> tuple[dict, bytes, int, int]:
    """`parts` of a file whose header may be deflated with D1 (taken from the spec, not the code)."""
    kind, flags, hlen = data[10], data[11], struct.unpack_from("<I", data, 12)[0]
    raw = data[16 : 16 + hlen]
    if flags & 1:
        d = zlib.decompressobj(zdict=spec_d1())
        raw = d.decompress(raw) + d.flush()
    return json.loads(raw), data[16 + hlen : -32], kind, flags


def craft(header, body: bytes = b"", *, kind=1, flags=0, version=1, magic=dga.MAGIC, hlen=None, checksum=None) -> bytes:
    """A file from parts, with a correct checksum unless one is given; `header` may be raw bytes."""
    raw = header if isinstance(header, bytes) else json.dumps(header).encode()
    out = struct.pack("<8sHBBI", magic, version, kind, flags, len(raw) if hlen is None else hlen) + raw + body
    return out + (hashlib.sha256(out).digest() if checksum is None else checksum)


def small_file(noise, **kw) -> bytes:
    g = Genome(100, (1, 2, 3), (0.01, 0.01, 0.02))
    return dga.dumps_genome(dga.GenomeFile(g, noise, ARCH, ENV, **kw))


def golden_bytes(name: str) -> bytes:
    return (VECTORS / name).read_bytes()


# --- golden vectors -------------------------------------------------------------------


def test_golden_table_is_the_one_recorded(noise):
    assert noise.to_json() == GOLDEN["noise"]


@pytest.mark.parametrize("name", sorted(GOLDEN["files"]))
def test_golden_file_checksum_and_size(name):
    data = golden_bytes(name)
    assert hashlib.sha256(data).hexdigest() == GOLDEN["files"][name]["sha256"]
    assert len(data) == GOLDEN["files"][name]["bytes"]


def test_writer_reproduces_every_golden_file_byte_for_byte(noise):
    blobs = make_vectors.build_bytes(noise)
    assert sorted(blobs) == sorted(GOLDEN["files"])
    for name, data in blobs.items():
        assert data == golden_bytes(name), name


@pytest.mark.parametrize("name", sorted(GOLDEN["files"]))
def test_golden_file_reads_and_decodes_to_its_checksum(name, table):
    rec = GOLDEN["files"][name]
    obj = dga.loads(golden_bytes(name))
    assert obj.arch.n_params == rec["n_params"]
    if rec["kind"] == "genome":
        assert isinstance(obj, dga.GenomeFile) and len(obj.genome) == rec["n_mutations"]
        theta = decode(obj.genome, obj.arch, table)
        assert params_sha256(theta) == rec["params_sha256"]
        assert params_sha256(decode_naive(obj.genome, obj.arch, table)) == rec["params_sha256"]
    else:
        assert isinstance(obj, dga.PopulationFile) and len(obj.genomes) == rec["n_members"]
        got = [params_sha256(decode(g, obj.arch, table)) for g in obj.genomes]
        assert got == rec["member_params_sha256"]


def test_golden_objects_round_trip(noise):
    for name, (obj, kw) in make_vectors.files(noise).items():
        back = dga.loads(golden_bytes(name))
        if isinstance(obj, dga.GenomeFile):
            assert back.genome == obj.genome and back.arch == obj.arch and back.env == obj.env
            assert back.genome.children == obj.genome.children, name
            assert back.meta == ({} if kw.get("strip_meta") else obj.meta), name
        else:
            assert back.genomes == obj.genomes and back.state == obj.state
            assert [g.children for g in back.genomes] == [g.children for g in obj.genomes], name


def test_golden_additions_use_what_they_pin():
    """Each new golden file exercises its addition: the derived key, D1, minimal width, node_child."""
    derived_h, _, _, _ = parts(golden_bytes("genome-mlp-derived.dga"))
    assert derived_h["derived"] == {"chain": "deepga-derived-v1", "code": "rice:8"}  # 2,000 >> 8 = 7: a unary part
    compressed = golden_bytes("genome-atari-large-compressed.dga")
    assert compressed[11] == 1 and compressed[16 + 1] & 0x20  # deflated, FDICT set
    h, _, _, _ = parts_d1(compressed)
    assert h["arrays"][0] == {"name": "seeds", "dtype": "bits:22", "shape": [4]} and "meta" in h
    h, _, _, _ = parts_d1(golden_bytes("genome-atari-large-derived-compressed.dga"))
    assert "meta" not in h and h["arrays"][0]["shape"] == [1] and h["arrays"][1]["name"] == "children"
    h, _, _, _ = parts(golden_bytes("population-mlp-derived.dga"))
    assert [a["name"] for a in h["arrays"]] == ["node_parent", "node_offset", "node_sigma", "members", "node_child"]
    assert "node_child" not in json.dumps(parts(golden_bytes("population-mlp.dga"))[0])


def test_golden_layout_by_hand():
    """Decode the 5-mutation file with nothing but the spec: preamble, JSON, bits:23 seeds, checksum."""
    data = golden_bytes("genome-mlp-5mut.dga")
    assert data[:8] == b"\x89DGA\r\n\x1a\n"
    version, kind, flags, hlen = struct.unpack_from("<HBBI", data, 8)
    assert (version, kind, flags) == (1, 1, 0)
    raw = data[16 : 16 + hlen]
    header = json.loads(raw)
    canonical = json.dumps(header, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode()
    assert raw == canonical
    assert header["sigmas"] == [[3, 0.005], [2, 0.002]]
    assert b'"sigmas":[[3,0.005],[2,0.002]]' in raw  # shortest decimals of the float32 values
    assert header["arrays"][0] == {"name": "seeds", "dtype": "bits:23", "shape": [6]}
    body = data[16 + hlen : -32]
    seed_bytes = -(-6 * 23 // 8)
    assert len(body) == seed_bytes + 8 * 8 * 2  # 18 bytes of seeds, then obs_mean and obs_std as <f8
    packed = int.from_bytes(body[:seed_bytes], "little")
    seeds = [(packed >> (23 * j)) & ((1 << 23) - 1) for j in range(6)]
    assert seeds == [4_194_301, 17, 8_388_000, 1_234_567, 77_777, 3_000_001]
    assert packed >> (23 * 6) == 0  # padding bits are zero
    assert np.frombuffer(body[seed_bytes : seed_bytes + 64], "<f8")[1] == 0.5
    assert data[-32:] == hashlib.sha256(data[:-32]).digest()


def _independent_offsets(init: int, children, modulus: int) -> list[int]:
    """formats/dga.md, Derived genomes, written again from the spec with hashlib alone."""
    ident = hashlib.sha256(b"deepga-derived-v1" + struct.pack("<QQ", init, modulus)).digest()
    out = []
    for j in children:
        ident = hashlib.sha256(ident + struct.pack("<I", j)).digest()
        out.append(int.from_bytes(ident[:8], "little") % modulus)
    return out


def _rice_by_hand(body: bytes, k: int, count: int) -> tuple[list[int], int]:
    """Rice-decode `count` indices bit by bit; returns them and the bits used."""
    bits = [(body[b // 8] >> (b % 8)) & 1 for b in range(len(body) * 8)]
    out, pos = [], 0
    for _ in range(count):
        q = 0
        while bits[pos]:
            q, pos = q + 1, pos + 1
        pos += 1
        r = sum(bits[pos + i] << i for i in range(k))
        pos += k
        out.append((q << k) | r)
    return out, pos


def test_golden_derived_layout_by_hand():
    """The derived MLP genome with nothing but the spec: init in bits:23, Rice-coded children, hashlib offsets."""
    data = golden_bytes("genome-mlp-derived.dga")
    header, body, kind, flags = parts(data)
    assert (kind, flags) == (1, 0)
    assert header["arrays"] == [{"name": "seeds", "dtype": "bits:23", "shape": [1]},
                                {"name": "children", "dtype": "<u1", "shape": [len(body) - 3]}]
    assert header["sigmas"] == [[3, 0.005], [3, 0.002]]
    init = int.from_bytes(body[:3], "little")
    k = int(header["derived"]["code"].split(":")[1])
    children, used = _rice_by_hand(body[3:], k, 6)
    assert (init, children) == (4_194_301, [0, 3, 1, 2_000, 5, 17])
    assert -(-used // 8) == len(body) - 3 and int.from_bytes(body[3:], "little") >> used == 0  # zero padding
    modulus = header["noise"]["length"] - 212 + 1
    back = dga.loads(data).genome
    assert list(back.offsets) == _independent_offsets(init, children, modulus)
    assert back.children == tuple(children)


def test_golden_compressed_layout_by_hand():
    """The compressed Atari genome: D1 from the spec inflates the header; seeds are bits:22."""
    data = golden_bytes("genome-atari-large-compressed.dga")
    stored = data[16 : 16 + struct.unpack_from("<I", data, 12)[0]]
    assert int.from_bytes(stored[2:6], "big") == zlib.adler32(spec_d1()) == 0x4876C447
    header, body, _, _ = parts_d1(data)
    raw = canonical = json.dumps(header, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode()
    assert zlib.decompressobj(zdict=spec_d1()).decompress(stored) == raw == canonical
    packed = int.from_bytes(body, "little")
    assert [(packed >> (22 * j)) & ((1 << 22) - 1) for j in range(4)] == [2_000_001, 17, 3_000_000, 123_456]
    assert len(body) == 11 and packed >> 88 == 0


def test_spec_dictionary_is_the_code_dictionary():
    d1 = spec_d1()
    assert d1 == encoding.D1
    assert (len(d1), zlib.adler32(d1)) == (2_274, 0x4876C447)
    assert hashlib.sha256(d1).hexdigest() == "b02a5029fd9e6c4bae2450f207a4ce7d1d197bdd260f6df1076c7b1fa7b317e8"


def test_spec_worked_examples():
    """The numbers formats/dga.md prints for the derived chain and the Rice code."""
    text = (ROOT / "formats" / "dga.md").read_text()
    ident = hashlib.sha256(b"deepga-derived-v1" + struct.pack("<QQ", 12345, 4_335_951)).hexdigest()
    assert f"`id_0 = {ident}`" in text
    assert _independent_offsets(12345, [0, 1, 7, 300], 4_335_951) == [1927669, 125807, 1258495, 340363]
    assert "offsets `1927669, 125807, 1258495, 340363`" in text
    assert encoding.rice_encode([0, 1, 7, 300], 6) == bytes.fromhex("0081e3b1") and "`00 81 E3 B1`" in text
    assert encoding.rice_best_k([0, 1, 7, 300]) == 6


def test_seed_bits_follow_the_table_length():
    paper = NoiseIdentity("numpy.random.RandomState.randn:float32", 123, 250_000_000, "a" * 64)
    header, body, _, _ = parts(small_file(paper))
    assert header["arrays"][0]["dtype"] == "bits:28"  # the paper's 28-bit seeds
    assert len(body) == 4 * 28 // 8  # 4 seeds in 14 bytes


# --- round trips ----------------------------------------------------------------------


@pytest.mark.parametrize("deflate", [False, True])
@pytest.mark.parametrize("seed_dtype", [None, "<u4", "bits:32"])
def test_genome_round_trip(noise, deflate, seed_dtype):
    g = Genome(8_000_000, (0, 8_388_000, 12), (0.002, 0.002, 0.0135))
    gf = dga.GenomeFile(
        g, noise, mlp((5,), 2, hidden=(4, 4), init="normc"), {"id": "Hopper-v5", "profile": "deepga-v1", "frame_skip": 4},
        obs_mean=np.array([0.0, -1.5, 2.0, 1e-9, 3.0]), obs_std=np.array([1.0, 0.5, 2.0, 1e-3, 7.0]),
        meta={"deepga": "0.1.0", "run_id": "r1", "generation": 3, "fitness": -12.25, "created": "2024-01-01"},
    )
    data = dga.dumps_genome(gf, deflate=deflate, seed_dtype=seed_dtype)
    assert data[11] == (1 if deflate else 0)
    back = dga.loads(data)
    assert back.genome == g and back.noise == noise and back.arch == gf.arch and back.env == gf.env
    assert back.meta == gf.meta
    np.testing.assert_array_equal(back.obs_mean, gf.obs_mean)
    np.testing.assert_array_equal(back.obs_std, gf.obs_std)
    assert dga.dumps_genome(back, deflate=deflate, seed_dtype=seed_dtype) == data


def test_sigma_is_written_as_the_shortest_float32_decimal(noise):
    for s, text in [(0.002, b"0.002"), (0.1, b"0.1"), (1e-05, b"1e-05"), (0.3333333432674408, b"0.33333334")]:
        g = Genome(1, (2,), (s,))
        raw = dga.dumps_genome(dga.GenomeFile(g, noise, ARCH, ENV))
        assert b'"sigmas":[[1,' + text + b"]]" in raw
        assert dga.loads(raw).genome == g


def test_population_round_trip(noise):
    root = Genome(10)
    a = root.child(20, 0.002)
    pop = (root, a, a.child(30, 0.002), a.child(31, 0.005), Genome(11).child(40, 0.002), a)
    pf = dga.PopulationFile(
        pop, noise, ARCH, ENV, state={"generation": 7, "best": {"score": 1.5}},
        arrays={"fitness": np.arange(6, dtype=np.float64), "episodes": np.arange(6, dtype=np.int64),
                "flags": np.array([1, 0, 1, 1, 0, 0], dtype=np.uint8)},
        obs_mean=np.zeros(8), obs_std=np.ones(8), meta={"run_id": "x"},
    )
    for deflate in (True, False):
        data = dga.dumps_population(pf, deflate=deflate)
        back = dga.loads(data)
        assert isinstance(back, dga.PopulationFile)
        assert back.genomes == pop and back.state == pf.state and back.meta == pf.meta and back.noise == noise
        assert sorted(back.arrays) == ["episodes", "fitness", "flags"]
        for k, v in pf.arrays.items():
            assert back.arrays[k].dtype == v.dtype and np.array_equal(back.arrays[k], v)
        np.testing.assert_array_equal(back.obs_std, np.ones(8))
        assert dga.dumps_population(back, deflate=deflate) == data


def test_population_forest_shares_prefixes():
    base = Genome(5)
    for i in range(10):
        base = base.child(100 + i, 0.002)  # 10 shared generations
    pop = [base.child(1000 + j, 0.002) for j in range(20)] + [base] * 3
    parent, offset, sigma, members = dga.population_nodes(pop)
    total = sum(len(g) for g in pop)
    assert total == 20 * 11 + 3 * 10
    assert len(parent) == 1 + 10 + 20  # root, the shared chain, one leaf per child
    assert len(parent) < total
    assert parent[0] == dga.NO_PARENT and offset[0] == 5 and sigma[0] == 0
    assert (parent[1:].astype(np.int64) < np.arange(1, len(parent))).all()
    assert members[-1] == members[-2] == members[-3] == 10


def test_empty_population(noise):
    pf = dga.PopulationFile((), noise, ARCH, ENV)
    assert dga.loads(dga.dumps_population(pf)).genomes == ()


def test_write_and_read_files(tmp_path, noise):
    gf = dga.loads(small_file(noise))
    path = tmp_path / "g.dga"
    assert dga.write(path, gf) == path.read_bytes()
    assert dga.read_genome(path).genome == gf.genome
    pop = tmp_path / "p.dga"
    dga.write(pop, dga.PopulationFile((gf.genome,), noise, ARCH, ENV))
    with pytest.raises(errors.DgaUnknownKindError, match=r"p\.dga: this is a population checkpoint \(kind 2\)"):
        dga.read_genome(pop)
    assert list(tmp_path.iterdir()) and not [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]


def test_readers_accept_non_canonical_json(noise):
    header, body, kind, _ = parts(small_file(noise))
    raw = json.dumps(dict(reversed(list(header.items()))), indent=2).encode()
    assert dga.loads(craft(raw, body)).genome == Genome(100, (1, 2, 3), (0.01, 0.01, 0.02))


def test_writer_refuses_a_header_over_1_mib(noise):
    gf = dga.GenomeFile(Genome(1), noise, ARCH, ENV, meta={"note": "x" * (1 << 20)})
    with pytest.raises(errors.DgaHeaderTooLargeError, match="exceeds the 1 MiB cap"):
        dga.dumps_genome(gf)


def test_error_names_the_file(tmp_path):
    path = tmp_path / "bad.dga"
    path.write_bytes(b"PK\x03\x04" + bytes(60))
    with pytest.raises(errors.DgaBadMagicError) as e:
        dga.read(path)
    assert str(e.value).startswith(f"{path}: not a .dga file") and e.value.path == str(path)


# --- one crafted file per reader error (formats/dga.md, "Reader errors") ----------------


def _genome_parts(noise):
    header, body, _, _ = parts(small_file(noise))
    return header, body


def _with(header, **changes):
    h = json.loads(json.dumps(header))
    h.update(changes)
    return h


def _population_parts(noise, **arrays):
    pf = dga.PopulationFile((Genome(1).child(2, 0.1), Genome(1)), noise, ARCH, ENV)
    header, body, _, _ = parts(dga.dumps_population(pf, deflate=False))
    return header, body


def _pop_with(noise, parent=None, sigma=None):
    header, _ = _population_parts(noise)
    p = np.array(parent if parent is not None else [dga.NO_PARENT, 0], "<u4")
    o = np.array([1, 2], "<u4")
    s = np.array(sigma if sigma is not None else [0.0, 0.1], "<f4")
    m = np.array([1, 0], "<u4")
    return craft(header, p.tobytes() + o.tobytes() + s.tobytes() + m.tobytes(), kind=2)


def _derived_genome(noise, children=(0, 5, 2)) -> Genome:
    g = Genome.derived_root(100)
    for j in children:
        g = g.derived_child(j, 0.01, derived.modulus(noise.length, ARCH.n_params))
    return g


def _derived_parts(noise):
    """Header and body of a derived genome file: seeds bits:23 [1], then children <u1 [2] (Rice K = 1, 9 bits)."""
    header, body, _, _ = parts(dga.dumps_genome(dga.GenomeFile(_derived_genome(noise), noise, ARCH, ENV)))
    assert header["derived"]["code"] == "rice:1" and len(body) == 3 + 2
    return header, body


def _derived_node_file(noise, child, offset=None) -> bytes:
    """A population of one derived root (node 0) and one mutation node (node 1) with `child` per node."""
    g = _derived_genome(noise, (4,))
    header, _, _, _ = parts(dga.dumps_population(dga.PopulationFile((g,), noise, ARCH, ENV), deflate=False))
    arrays = [np.array([dga.NO_PARENT, 0], "<u4"), np.array([100, g.offsets[0] if offset is None else offset], "<u4"),
              np.array([0.0, 0.01], "<f4"), np.array([1], "<u4"), np.array(child, "<u4")]
    header["arrays"][-1]["shape"] = [len(child)]
    return craft(header, b"".join(a.tobytes() for a in arrays), kind=2)


def derived_cases(noise):
    """(error class, file bytes, message fragment) for the derived encoding and the dictionary D1."""
    h, body = _derived_parts(noise)
    assert dga.loads(craft(h, body)).genome.children == (0, 5, 2)  # the base case is valid
    seeds, kids = h["arrays"]
    code = h["derived"]
    plain = {k: v for k, v in h.items() if k != "derived"}
    other_dict = zlib.compressobj(9, zdict=b"another dictionary")
    other = other_dict.compress(json.dumps(h).encode()) + other_dict.flush()
    rice0 = encoding.rice_encode([0, 5, 2], 0)
    # [2^31 - 1, 0, 0] with K = 31, its first bit set: a unary run of 32 ones, an index of 32 << 31
    too_big = encoding.rice_encode([2**31 - 1, 0, 0], 31)
    too_big = (int.from_bytes(too_big, "little") | 1).to_bytes(len(too_big), "little")
    E = errors
    return [
        (E.DgaHeaderError, craft(_with(h, derived=dict(code, chain="deepga-derived-v2")), body), "derived must be"),
        (E.DgaHeaderError, craft(_with(h, derived=dict(code, code="rice:32")), body), "K in [0, 31]"),
        (E.DgaHeaderError, craft(_with(h, derived=dict(code, code="rice:01")), body), "derived must be"),
        (E.DgaHeaderError, craft(_with(h, derived=dict(code, code="bits:8")), body), "derived must be"),
        (E.DgaHeaderError, craft(_with(h, derived=dict(code, extra=1)), body), "derived must be"),
        (E.DgaHeaderError, craft(_with(h, derived="rice:1"), body), "derived must be"),
        (E.DgaHeaderError, craft(other, body, flags=1), "asks for preset dictionary"),
        (E.DgaBodyError, craft(_with(h, arrays=[dict(seeds, shape=[2]), kids]), body[:3] + bytes(3) + body[3:]),
         "holds the init offset alone"),
        (E.DgaBodyError, craft(_with(h, arrays=[seeds]), body[:3]), "required array 'children' is missing"),
        (E.DgaBodyError, craft(_with(h, arrays=[seeds, dict(kids, dtype="<u4")]), body + bytes(6)), "must have dtype in"),
        (E.DgaBodyError, craft(_with(h, derived=dict(code, code="rice:0")), body[:3] + b"\xff\xff"),
         "ends inside the Rice code of mutation 1"),
        (E.DgaBodyError, craft(h, body[:3] + body[3:4]), "needs 2 bytes but only 1 remain"),
        (E.DgaBodyError, craft(_with(h, derived=dict(code, code="rice:0"), arrays=[seeds, dict(kids, shape=[3])]),
                               body[:3] + rice0 + b"\0"), "1 bytes more than"),
        (E.DgaBodyError, craft(h, body[:-1] + bytes([body[-1] | 0x80])), "non-zero padding bits"),
        (E.DgaBodyError, craft(_with(h, derived=dict(code, code="rice:31"), arrays=[seeds, dict(kids, shape=[len(too_big)])]),
                               body[:3] + too_big), "is not below 4,294,967,295"),
        (E.DgaBodyError, craft(_with(h, sigmas=[[10**30, 0.01]]), body), "cannot hold"),
        (E.DgaBodyError, craft(_with(h, arrays=[seeds, dict(kids, name="kids")]), body), "unexpected arrays ['kids']"),
        (E.DgaBodyError, craft(_with(plain, arrays=[dict(seeds, shape=[4]), kids]), pack4(noise) + body[3:]),
         "unexpected arrays ['children']"),
        (E.DgaSeedRangeError, craft(_with(h, noise=dict(h["noise"], length=100)), body), "no offset can be derived"),
        (E.DgaBodyError, _derived_node_file(noise, [5, 4]), "a root's is 0 (derived)"),
        (E.DgaBodyError, _derived_node_file(noise, [dga.NO_PARENT, 4]), "its parent node 0 is not derived"),
        (E.DgaBodyError, _derived_node_file(noise, [0, 4], offset=7), "but its child index 4 derives offset"),
        (E.DgaBodyError, _derived_node_file(noise, [0, 4, 4]), "node_child has 3 entries for 2 nodes"),
    ]


def pack4(noise) -> bytes:
    """The seeds of `_derived_genome` written plain: init and three offsets in bits:23."""
    g = _derived_genome(noise)
    return encoding.pack_bits([g.init, *g.offsets], 23)


def cases(noise):
    """(error class, file bytes, message fragment): each file has exactly one defect."""
    h, body = _genome_parts(noise)
    good = craft(h, body)
    assert dga.loads(good)  # the base case is valid
    seeds = h["arrays"][0]
    obs = {"obs_norm": {"mean": "m", "std": "s"},
           "arrays": [seeds, {"name": "m", "dtype": "<f8", "shape": [8]}, {"name": "s", "dtype": "<f8", "shape": [8]}]}
    nan_body = body + np.r_[np.zeros(7), np.nan].tobytes() + np.ones(8).tobytes()
    bad_arch = json.loads(json.dumps(h["arch"]))
    bad_arch["layers"][0]["kind"] = "lstm"
    E = errors
    return [
        (E.DgaTruncatedError, good[:47], "shorter than the 48-byte minimum"),
        (E.DgaTruncatedError, craft(h, body, hlen=5000)[:200], "its header alone needs"),
        (E.DgaBadMagicError, craft(h, body, magic=b"\x89DGB\r\n\x1a\n"), "not a .dga file"),
        (E.DgaBadMagicError, b"{" + good[1:], "not a .dga file"),
        (E.DgaUnsupportedVersionError, craft(h, body, version=2), "version 2 is not supported"),
        (E.DgaUnknownKindError, craft(h, body, kind=3), "container kind 3 is unknown"),
        (E.DgaUnknownKindError, craft(h, body, kind=0), "container kind 0 is unknown"),
        (E.DgaBadFlagsError, craft(h, body, flags=2), "flags byte is 0x02"),
        (E.DgaBadFlagsError, craft(h, body, flags=0x81), "flags byte is 0x81"),
        (E.DgaHeaderTooLargeError, craft(h, body, hlen=(1 << 20) + 1), "exceeds the 1 MiB cap"),
        (E.DgaChecksumError, good[:100] + bytes([good[100] ^ 1]) + good[101:], "checksum does not match"),
        (E.DgaChecksumError, good[:-1], "checksum does not match"),
        (E.DgaChecksumError, good[:-32] + bytes(32), "checksum does not match"),
        (E.DgaHeaderError, craft(b"\x78\x9c" + bytes(20), body, flags=1), "deflated header is corrupt"),
        (E.DgaHeaderError, craft(zlib.compress(b" " * ((1 << 20) + 1)), body, flags=1), "at most 1 MiB"),
        (E.DgaHeaderError, craft(zlib.compress(json.dumps(h).encode()) + b"xx", body, flags=1), "one zlib stream"),
        (E.DgaHeaderError, craft(json.dumps(h).encode()[:-1] + b"\xff", body), "not UTF-8"),
        (E.DgaHeaderError, craft(json.dumps(h).encode()[:-1], body), "not valid JSON"),
        (E.DgaHeaderError, craft(b"[" * 100_000 + b"]" * 100_000, body), "nested too deeply"),
        (E.DgaHeaderError, craft(b"[1, 2]", body), "must be a JSON object"),
        (E.DgaHeaderError, craft(json.dumps(_with(h, meta={"x": float("nan")})).encode(), body), "NaN is not allowed"),
        (E.DgaHeaderError, craft(_with(h, weights=[1]), body), "unknown keys ['weights']"),
        (E.DgaHeaderError, craft({k: v for k, v in h.items() if k != "env"}, body), "lacks required keys ['env']"),
        (E.DgaHeaderError, craft(_with(h, format="dga/2"), body), "format must be 'dga/1'"),
        (E.DgaHeaderError, craft(_with(h, arrays={"seeds": 1}), body), "'arrays' must be a list"),
        (E.DgaHeaderError, craft(_with(h, arrays=[dict(seeds, dtype="bits:33")]), body), "malformed"),
        (E.DgaHeaderError, craft(_with(h, arrays=[dict(seeds, dtype="bits:07")]), body), "malformed"),
        (E.DgaHeaderError, craft(_with(h, arrays=[dict(seeds, shape=[4.0])]), body), "malformed"),
        (E.DgaHeaderError, craft(_with(h, arrays=[dict(seeds, shape=[-4])]), body), "malformed"),
        (E.DgaHeaderError, craft(_with(h, arrays=[seeds, seeds]), body), "declared twice"),
        (E.DgaHeaderError, craft(_with(h, noise=dict(h["noise"], seed="123")), body), "noise identity"),
        (E.DgaHeaderError, craft(_with(h, noise=dict(h["noise"], sha256=h["noise"]["sha256"].upper())), body), "lowercase hex"),
        (E.DgaHeaderError, craft(_with(h, noise=dict(h["noise"], extra=1)), body), "noise identity"),
        (E.DgaHeaderError, craft(_with(h, env={"id": "CartPole-v1"}), body), "env must be an object"),
        (E.DgaHeaderError, craft(_with(h, meta=[1]), body), "meta must be a JSON object"),
        (E.DgaHeaderError, craft(_with(h, obs_norm={"mean": ["m"], "std": "s"}), body), "obs_norm must be"),
        (E.DgaHeaderError, craft(_with(h, sigmas=[[2, 0.01], [2, 0.02]]), body), "cover 4 mutations but the genome has 3"),
        (E.DgaHeaderError, craft(_with(h, sigmas=[[10**30, 0.01]]), body), "cover 1,000,000,000,000,000,000,000,000,000,000"),
        (E.DgaHeaderError, craft(_with(h, sigmas=[[0, 0.01], [3, 0.01]]), body), "count >= 1"),
        (E.DgaHeaderError, craft(_with(h, sigmas=[[True, 0.01], [2, 0.01]]), body), "count >= 1"),
        (E.DgaHeaderError, craft(_with(h, sigmas=[[3, "0.01"]]), body), "finite float32"),
        (E.DgaHeaderError, craft(_with(h, sigmas=[[3, 1e39]]), body), "not a finite float32"),
        (E.DgaHeaderError, craft(_with(h, sigmas=[[3, 0.01, 1]]), body), "runs"),
        (E.DgaHeaderError, craft(_with(h, state={}), body), "unknown keys ['state']"),  # genomes have no state
        (E.DgaArchitectureError, craft(_with(h, arch=bad_arch), body), "kind must be one of"),
        (E.DgaArchitectureError, craft(_with(h, arch=[1]), body), "must be a JSON object"),
        (E.DgaBodyError, craft(h, body[:-1]), "needs 12 bytes but only 11 remain"),
        (E.DgaBodyError, craft(h, body[:-1] + bytes([body[-1] | 0x80])), "padding bits"),
        (E.DgaBodyError, craft(_with(h, **obs), nan_body), "non-finite floats"),
        (E.DgaBodyError, craft(_with(h, obs_norm=obs["obs_norm"]), body), "required array 'm' is missing"),
        (E.DgaBodyError, craft(_with(h, arrays=[dict(seeds, dtype="<u8", shape=[4])]), bytes(32)), "must have dtype in"),
        (E.DgaBodyError, craft(_with(h, arrays=[dict(seeds, shape=[2, 2])]), body), "1 dimension"),
        (E.DgaBodyError, craft(_with(h, arrays=[dict(seeds, shape=[0])], sigmas=[]), b""), "seeds array is empty"),
        (E.DgaBodyError, craft(_with(h, arrays=[{"name": "x", "dtype": "<u1", "shape": [1]}], sigmas=[]), b"\0"), "'seeds' is missing"),
        (E.DgaBodyError, craft(_with(h, arrays=[seeds, {"name": "x", "dtype": "<u1", "shape": [1]}]), body + b"\0"), "unexpected arrays"),
        (E.DgaBodyError, _pop_with(noise, parent=[1, dga.NO_PARENT]), "not an earlier node"),
        (E.DgaBodyError, _pop_with(noise, parent=[dga.NO_PARENT, 1]), "not an earlier node"),
        (E.DgaBodyError, _pop_with(noise, sigma=[0.5, 0.1]), "a root's node_sigma MUST be 0"),
        (E.DgaTrailingBytesError, craft(h, body + b"\0"), "1 bytes follow the declared arrays"),
        (E.DgaTrailingBytesError, craft(h, body + bytes(1000)), "1,000 bytes follow"),
    ] + derived_cases(noise)


def test_every_error_class_of_the_spec_has_a_case(noise):
    covered = {cls for cls, _, _ in cases(noise)}
    dga_errors = {c for c in vars(errors).values() if isinstance(c, type) and issubclass(c, errors.DgaError)}
    decode_time = {c for c in dga_errors if c.__name__ == "NonFiniteWeightsError"}  # a decoder's, not the reader's
    assert dga_errors - covered - decode_time - {errors.DgaError, errors.DgaSeedRangeError} == set()


def test_crafted_files_raise_exactly_their_error(noise):
    for cls, data, fragment in cases(noise):
        with pytest.raises(errors.DgaError) as e:
            dga.loads(data)
        assert type(e.value) is cls, (cls.__name__, type(e.value).__name__, str(e.value))
        assert fragment in str(e.value), (fragment, str(e.value))
        assert "\n" not in str(e.value) and len(str(e.value)) < 600


def test_member_pointing_past_the_nodes(noise):
    header, body = _population_parts(noise)
    m = np.array([1, 7], "<u4").tobytes()
    with pytest.raises(errors.DgaBodyError, match="points at node 7 of 2"):
        dga.loads(craft(header, body[:-8] + m, kind=2))


def test_population_node_arrays_must_agree(noise):
    header, body = _population_parts(noise)
    header = json.loads(json.dumps(header))
    header["arrays"][2]["shape"] = [1]  # node_sigma one short
    with pytest.raises(errors.DgaBodyError, match="node arrays differ in length"):
        dga.loads(craft(header, body[:16] + body[16:20] + body[24:], kind=2))


def test_errors_come_in_the_spec_order(noise):
    h, body = _genome_parts(noise)
    # a schema error and trailing bytes: the header is checked first
    assert_raises(errors.DgaHeaderError, craft(_with(h, weights=1), body + b"\0"))
    # an architecture error and a body error: the architecture first
    bad_arch = _with(h["arch"], init="xavier")
    assert_raises(errors.DgaArchitectureError, craft(_with(h, arch=bad_arch), body[:-1]))
    # a header error and an architecture error: the header first
    assert_raises(errors.DgaHeaderError, craft(_with(h, arch=bad_arch, sigmas=[]), body))
    # padding bits and trailing bytes: the body error first
    assert_raises(errors.DgaBodyError, craft(h, body[:-1] + bytes([body[-1] | 0x80]) + b"\0"))
    # bad magic and a header length past the end: the magic first
    assert_raises(errors.DgaBadMagicError, craft(h, body, magic=b"NOTADGA!", hlen=99_999))
    # a huge header length in a short file: too large before truncated
    assert_raises(errors.DgaHeaderTooLargeError, craft(h, body, hlen=1 << 30))
    # a wrong version and wrong flags: the version first
    assert_raises(errors.DgaUnsupportedVersionError, craft(h, body, version=9, flags=0xFF))


def assert_raises(cls, data):
    with pytest.raises(errors.DgaError) as e:
        dga.loads(data)
    assert type(e.value) is cls, (cls.__name__, type(e.value).__name__, str(e.value))


def test_decode_time_errors(noise, table, tmp_path):
    # DgaSeedRangeError: an offset whose window runs past the table
    limit = len(table) - atari_large().n_params
    gf = dga.GenomeFile(Genome(0, (limit + 1,), (0.1,)), noise, atari_large(), ENV)
    back = dga.loads(dga.dumps_genome(gf))
    with pytest.raises(errors.DgaSeedRangeError, match=f"seed offset {limit + 1:,} is out of range"):
        decode(back.genome, back.arch, table)
    # NoiseTableMismatchError: the genome names a table other than the one supplied
    other = NoiseTable.open(NoiseSpec(length=1000), cache_dir=tmp_path)
    with pytest.raises(errors.NoiseTableMismatchError, match="use the table the genome names"):
        open_for(back.noise, noise_file=other.path)


# --- bad golden files and the conformance runner (formats/dga.md, "Conformance") ------------------


BAD = GOLDEN["bad"]
DECODE_TIME = {"NoiseTableMismatchError"}  # and DgaSeedRangeError for a `decode-*` file


def test_bad_files_are_the_crafted_bytes(noise):
    crafted = make_vectors.crafted.bad(noise)
    assert sorted(n for n, _, _, _ in crafted) == sorted(BAD) == sorted(p.name for p in (VECTORS / "bad").glob("*.dga"))
    for name, error, _, data in crafted:
        assert (VECTORS / "bad" / name).read_bytes() == data, name
        assert BAD[name]["error"] == error and BAD[name]["sha256"] == hashlib.sha256(data).hexdigest()


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_file_raises_the_error_the_spec_names(name, table):
    data = (VECTORS / "bad" / name).read_bytes()
    if name.startswith("decode-"):  # read-time valid; decoding against the 2^23 table fails
        from deepga_cli.genome import conformance

        dga.loads(data)
        assert conformance.result(VECTORS / "bad" / name, table.path.parents[1]) == {"error": BAD[name]["error"]}
        return
    with pytest.raises(errors.DgaError) as e:
        dga.loads(data)
    assert type(e.value) is getattr(errors, BAD[name]["error"]), (name, type(e.value).__name__, str(e.value))
    assert "\n" not in str(e.value)


def test_every_reader_error_class_has_a_bad_file():
    named = {rec["error"] for rec in BAD.values()}
    dga_errors = {c.__name__ for c in vars(errors).values() if isinstance(c, type) and issubclass(c, errors.DgaError)}
    assert dga_errors - {"DgaError"} <= named
    assert {"NoiseTableMismatchError", "NonFiniteWeightsError"} <= named  # the decode-time errors
    assert sum(name.startswith("order-") for name in BAD) >= 10


def test_deepga_passes_the_conformance_runner(table):
    """check.py runs deepga's decoder command over every good and bad vector: all pass."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=str(ROOT), DEEPGA_CACHE_DIR=str(table.path.parents[1]))
    cmd = [sys.executable, str(VECTORS / "check.py"), sys.executable, "-m", "deepga_cli.genome.conformance"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    n = len(GOLDEN["files"]) + len(BAD)
    assert f"{n} of {n} vectors pass" in proc.stdout


def test_conformance_runner_reports_a_wrong_decoder(tmp_path):
    """A decoder that reads everything as valid fails every bad vector (and the runner exits 1)."""
    import subprocess
    import sys

    fake = tmp_path / "fake.py"
    fake.write_text("import sys, json\nfor _ in sys.argv[1:]: print(json.dumps({'params_sha256': []}))\n")
    proc = subprocess.run([sys.executable, str(VECTORS / "check.py"), sys.executable, str(fake)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 1
    assert proc.stdout.count("FAIL") == len(BAD) + sum(1 for r in GOLDEN["files"].values()
                                                       if r.get("member_params_sha256", [None]) != [])


def test_conformance_decoder_output(table, capsys, monkeypatch):
    from deepga_cli.genome import conformance

    monkeypatch.setenv("DEEPGA_CACHE_DIR", str(table.path.parents[1]))

    assert conformance.main([str(VECTORS / "genome-mlp-5mut.dga"), str(VECTORS / "bad" / "trailing-bytes.dga")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert json.loads(lines[0]) == {"params_sha256": [GOLDEN["files"]["genome-mlp-5mut.dga"]["params_sha256"]]}
    assert json.loads(lines[1]) == {"error": "DgaTrailingBytesError"}


# --- the JSON, shape and layer rules of issue 20 (formats/dga.md, "JSON" and "Body") ---------------


def test_golden_headers_are_the_strict_json_the_spec_asks_for():
    """Every good golden file is canonical: no duplicate keys, ASCII, shallow (so no v1 file changed meaning)."""
    for name in GOLDEN["files"]:
        obj = dga.loads(golden_bytes(name))
        assert obj.arch.to_json()["layers"] == parts_d1(golden_bytes(name))[0]["arch"]["layers"], name


def test_sigma_decimal_goes_through_float64(noise):
    g = dga.loads(golden_bytes("genome-mlp-sigma-via-float64.dga")).genome
    assert g.sigmas[0] == 1.0  # directly to float32 it would be 1 + 2^-23


def test_loose_population_reads(noise):
    pop = dga.loads(golden_bytes("population-mlp-loose.dga"))
    assert pop.genomes.n_nodes == 3 and [len(g) for g in pop.genomes] == [1, 0]
    assert all(g.children is None for g in pop.genomes)  # node_child present, no member derived


def test_long_chain_population_is_read_without_expanding_members(noise):
    """20,000 nodes in one chain, each a member: reading is linear; a member is built when asked for."""
    n = 20_000
    header, _ = _population_parts(noise)
    header = json.loads(json.dumps(header))
    for a in header["arrays"]:
        a["shape"] = [n]
    parent = np.r_[dga.NO_PARENT, np.arange(n - 1)].astype("<u4")
    offset = np.arange(n, dtype="<u4")
    sigma = np.r_[0.0, np.full(n - 1, 0.01)].astype("<f4")
    body = parent.tobytes() + offset.tobytes() + sigma.tobytes() + np.arange(n, dtype="<u4").tobytes()
    pop = dga.loads(craft(header, body, kind=2))
    assert len(pop.genomes) == n and max(pop.genomes.lengths()) == n - 1
    last = pop.genomes[-1]
    assert len(last) == n - 1 and last.offsets[:3] == (1, 2, 3) and last.init == 0
    assert pop.genomes[:2] == (Genome(0), Genome(0, (1,), (0.01,)))


def test_long_derived_genome_reads_its_offsets(noise):
    kids = list(np.random.default_rng(0).integers(0, 40, 20_000))
    g = Genome.derived_root(5)
    modulus = derived.modulus(noise.length, ARCH.n_params)
    for j in kids[:50]:
        g = g.derived_child(int(j), 0.01, modulus)
    offsets = derived.offsets(5, [int(j) for j in kids], modulus)
    assert offsets[:50] == g.offsets  # the batched hash chain is the step-by-step one
    gf = dga.GenomeFile(Genome(5, offsets, (0.01,) * len(kids), tuple(int(j) for j in kids)), noise, ARCH, ENV)
    back = dga.loads(dga.dumps_genome(gf)).genome
    assert back == gf.genome and back.children == gf.genome.children


@pytest.mark.parametrize("raw, fragment", [
    (b'{"a":1,"a":2}', "appears twice"),
    (b'{"a":"\\ud800"}', "lone surrogate"),
    (b'{"\\udfff":1}', "lone surrogate"),
    (b'{"a":1e400}', "overflows a float64"),
    (b'{"a":-1e400}', "overflows a float64"),
    (b'{"a":' + b"[" * 64 + b"]" * 64 + b"}", "more than 64 levels"),
])
def test_strict_json(raw, fragment):
    with pytest.raises(errors.DgaHeaderError, match=fragment):
        dga.loads(craft(raw))


def test_valid_surrogate_pairs_and_escaped_backslashes_are_text(noise):
    h, body = _genome_parts(noise)
    for value in ("\U0001F600", "\\ud800"):
        assert dga.loads(craft(_with(h, meta={"note": value}), body)).meta == {"note": value}


def test_info_prints_file_strings_as_text(tmp_path, noise):
    """A header string with rich markup or control characters is printed as it is, not interpreted."""
    from click.testing import CliRunner

    from deepga_cli.cli.main import cli

    h, body = _genome_parts(noise)
    path = tmp_path / "odd.dga"
    path.write_bytes(craft(_with(h, meta={"note": "[/bold]\x1b[31m"}, env=dict(ENV, id="[red]X-v0")), body))
    result = CliRunner().invoke(cli, ["info", str(path)])
    assert result.exit_code == 0, result.output
    assert "[/bold]\\x1b[31m" in result.output and "[red]X-v0" in result.output


def test_spec_generator_check_values(table):
    """formats/dga.md, Noise table: the first 16 values and the prefix hashes it prints are the table's."""
    import re

    text = (ROOT / "formats" / "dga.md").read_text()
    section = text.split("## Noise table", 1)[1].split("## Architecture description", 1)[0]
    first16 = re.search(r"their 64 bytes are\s+`([0-9a-f]{128})`", section).group(1)
    assert np.asarray(table.window(0, 16), dtype="<f4").tobytes().hex() == first16
    decimals = re.search(r"shortest decimals\): `([^`]+)`", section).group(1)
    assert [np.float32(x) for x in decimals.replace("\n", " ").split(",")] == list(table.window(0, 16))
    hashes = dict(re.findall(r"(2\^20|2\^23|250,000,000)[^`]*`([0-9a-f]{64})`", section))
    assert hashlib.sha256(np.asarray(table.window(0, 1 << 20), "<f4").tobytes()).hexdigest() == hashes["2^20"]
    assert table.identity.sha256 == hashes["2^23"] == GOLDEN["noise"]["sha256"]
    assert hashes["250,000,000"] in encoding.D1.decode()  # the paper table's identity D1 was built with
    # chunks of any size give the same stream (the polar method's cached value carries over)
    rs = np.random.RandomState(123)
    chunked = np.concatenate([rs.randn(n) for n in (1, 6, 3, 6)]).astype(np.float32)
    assert chunked.tobytes() == np.asarray(table.window(0, 16), np.float32).tobytes()


def test_spec_generator_without_numpy(table):
    """The generator exactly as formats/dga.md describes it (MT19937, genrand_res53, polar method), in plain
    Python, gives the table's first 2,001 values: an odd count, so the cached second value is used."""
    import math

    mt, index = [123], 624
    for i in range(1, 624):
        mt.append((1812433253 * (mt[-1] ^ (mt[-1] >> 30)) + i) & 0xFFFFFFFF)

    def next32() -> int:
        nonlocal index
        if index == 624:
            for i in range(624):
                y = (mt[i] & 0x80000000) | (mt[(i + 1) % 624] & 0x7FFFFFFF)
                mt[i] = mt[(i + 397) % 624] ^ (y >> 1) ^ (0x9908B0DF if y & 1 else 0)
            index = 0
        y = mt[index]
        index += 1
        y ^= y >> 11
        y ^= (y << 7) & 0x9D2C5680
        y ^= (y << 15) & 0xEFC60000
        return y ^ (y >> 18)

    def double() -> float:
        a, b = next32() >> 5, next32() >> 6
        return (a * 67108864.0 + b) / 9007199254740992.0

    cached, out = None, []
    while len(out) < 2001:
        if cached is not None:
            out.append(cached)
            cached = None
            continue
        while True:
            x1, x2 = 2 * double() - 1, 2 * double() - 1
            r2 = x1 * x1 + x2 * x2
            if 0 < r2 < 1:
                break
        f = math.sqrt(-2 * math.log(r2) / r2)
        cached = f * x1
        out.append(f * x2)
    assert np.asarray(out, np.float32).tobytes() == np.asarray(table.window(0, 2001), np.float32).tobytes()


def test_writer_refuses_obs_norm_the_reader_rejects(noise):
    image = atari_large()
    for arch, std in ((image, np.ones(1)), (ARCH, np.r_[np.ones(7), 0.0])):
        gf = dga.GenomeFile(Genome(1), noise, arch, ENV, obs_mean=np.zeros(len(std)), obs_std=std)
        with pytest.raises(ValueError, match="obs_norm is for vector inputs"):
            dga.dumps_genome(gf)
