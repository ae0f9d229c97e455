"""Reader and writer of the `.dga` format v1 (specified in ``formats/dga.md``).

A genome file (kind 1) holds one genome with its noise table identity,
architecture, environment and provenance; a population file (kind 2) holds
many genomes as a forest of shared mutation nodes plus the training loop's
state, for exact resume.  A derived genome (paper SI, smaller seeds) is
stored as its child indices and read back with its offsets recomputed;
`compress` writes the smallest file that decodes to the same weights.  Every
way a file can be wrong raises its own `DgaError` subclass; nothing here
executes code from a file.
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from deepga_cli.errors import (
    DgaArchitectureError,
    DgaBadFlagsError,
    DgaBadMagicError,
    DgaBodyError,
    DgaChecksumError,
    DgaError,
    DgaHeaderError,
    DgaHeaderTooLargeError,
    DgaSeedRangeError,
    DgaTrailingBytesError,
    DgaTruncatedError,
    DgaUnknownKindError,
    DgaUnsupportedVersionError,
)
from deepga_cli.genome import derived
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.atomic import write_atomic
from deepga_cli.genome.encoding import (
    canonical_json,
    deflate as deflate_bytes,
    inflate,
    pack_bits,
    rice_best_k,
    rice_decode,
    rice_encode,
    rice_k,
    sigma_json,
    unpack_bits,
)
from deepga_cli.genome.genome import Genome, f32, sigma_runs
from deepga_cli.genome.noise import NoiseIdentity

MAGIC = b"\x89DGA\r\n\x1a\n"
VERSION = 1
KIND_GENOME, KIND_POPULATION = 1, 2
FLAG_DEFLATE = 1
PREAMBLE = struct.Struct("<8sHBBI")  # magic, version, kind, flags, header_len: 16 bytes
DIGEST = 32
MAX_HEADER = 1 << 20
NO_PARENT = 0xFFFFFFFF
DERIVED_CHAIN = derived.DOMAIN.decode()  # "deepga-derived-v1", the only chain of format v1
DTYPES = {"<u1": 1, "<u4": 4, "<u8": 8, "<i8": 8, "<f4": 4, "<f8": 8}
TOP_KEYS = {
    KIND_GENOME: {"format", "noise", "arch", "env", "arrays", "sigmas", "derived", "obs_norm", "meta"},
    KIND_POPULATION: {"format", "noise", "arch", "env", "arrays", "obs_norm", "meta", "state"},
}


@dataclass(frozen=True)
class GenomeFile:
    """One genome and everything needed to decode and play it."""

    genome: Genome
    noise: NoiseIdentity
    arch: Architecture
    env: dict  # {"id": ..., "profile": ...}
    obs_mean: np.ndarray | None = None
    obs_std: np.ndarray | None = None
    meta: dict = field(default_factory=dict)


@dataclass(frozen=True)
class PopulationFile:
    """Many genomes sharing one table, architecture and environment, plus resume state."""

    genomes: tuple[Genome, ...]
    noise: NoiseIdentity
    arch: Architecture
    env: dict
    state: dict = field(default_factory=dict)
    arrays: dict = field(default_factory=dict)  # extra named arrays, e.g. "fitness"
    obs_mean: np.ndarray | None = None
    obs_std: np.ndarray | None = None
    meta: dict = field(default_factory=dict)


# --- helpers ---------------------------------------------------------------


def _array_size(dtype: str, shape) -> int:
    count = math.prod(shape)
    if dtype in DTYPES:
        return count * DTYPES[dtype]
    k = int(dtype.split(":", 1)[1])
    return -(-count * k // 8)


def _seed_bits(noise: NoiseIdentity) -> int:
    """Bits that address every offset of the table: 28 for the paper's 250M floats."""
    return max(1, (noise.length - 1).bit_length())


# --- writing ---------------------------------------------------------------


def _assemble(kind: int, header: dict, body: list[bytes], deflate: bool, dictionary: bool = False) -> bytes:
    raw = canonical_json(header)
    if len(raw) > MAX_HEADER:
        raise DgaHeaderTooLargeError(f"header of {len(raw):,} bytes exceeds the 1 MiB cap")
    deflate = deflate or dictionary
    stored = deflate_bytes(raw, dictionary) if deflate else raw
    if len(stored) > MAX_HEADER:
        raise DgaHeaderTooLargeError(f"stored header of {len(stored):,} bytes exceeds the 1 MiB cap")
    flags = FLAG_DEFLATE if deflate else 0
    out = PREAMBLE.pack(MAGIC, VERSION, kind, flags, len(stored)) + stored + b"".join(body)
    return out + hashlib.sha256(out).digest()


def _common_header(noise, arch, env, meta, obs_mean, obs_std, arrays, body):
    header = {"format": "dga/1", "noise": noise.to_json(), "arch": arch.to_json(), "env": dict(env)}
    if meta:
        header["meta"] = dict(meta)
    if (obs_mean is None) != (obs_std is None):
        raise ValueError("obs_mean and obs_std go together")
    if obs_mean is not None:
        for name, a in (("obs_mean", obs_mean), ("obs_std", obs_std)):
            a = np.asarray(a, dtype="<f8")
            arrays.append({"name": name, "dtype": "<f8", "shape": list(a.shape)})
            body.append(a.tobytes())
        header["obs_norm"] = {"mean": "obs_mean", "std": "obs_std"}
    return header


def dumps_genome(gf: GenomeFile, deflate: bool = False, seed_dtype: str | None = None, dictionary: bool = False) -> bytes:
    """The bytes of a genome file.

    Seeds are bit-packed at the table's width unless `seed_dtype`; a derived
    genome is written as its init and Rice-coded child indices; `dictionary`
    deflates the header with the preset dictionary D1 (implies `deflate`).
    """
    g = gf.genome
    seeds = [g.init] if g.children is not None else [g.init, *g.offsets]
    dtype = seed_dtype or f"bits:{_seed_bits(gf.noise)}"
    if dtype == "<u4":
        seed_bytes = np.asarray(seeds, dtype="<u4").tobytes()
    else:
        seed_bytes = pack_bits(seeds, int(dtype.split(":")[1]))
    arrays = [{"name": "seeds", "dtype": dtype, "shape": [len(seeds)]}]
    body = [seed_bytes]
    extra = {}
    if g.children is not None:
        modulus = derived.modulus(gf.noise.length, gf.arch.n_params)
        if modulus < 1 or derived.offsets(g.init, g.children, modulus) != g.offsets:
            raise ValueError("the derived genome's offsets do not follow from its child indices for this noise"
                             " table and architecture; it was derived for another table or network")
        k = rice_best_k(g.children)
        body.append(rice_encode(g.children, k))
        arrays.append({"name": "children", "dtype": "<u1", "shape": [len(body[-1])]})
        extra["derived"] = {"chain": DERIVED_CHAIN, "code": f"rice:{k}"}
    header = _common_header(gf.noise, gf.arch, gf.env, gf.meta, gf.obs_mean, gf.obs_std, arrays, body)
    header.update(extra)
    header["sigmas"] = [[c, sigma_json(s)] for c, s in sigma_runs(g.sigmas)]
    header["arrays"] = arrays
    return _assemble(KIND_GENOME, header, body, deflate, dictionary)


def population_nodes(genomes) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The forest of shared prefixes: (parent, offset, sigma) per node and each genome's node."""
    parent, offset, sigma, _, members = _forest(genomes)
    return parent, offset, sigma, members


def _forest(genomes) -> tuple[np.ndarray, ...]:
    """`population_nodes` plus each node's child index (NOT_DERIVED where none; 0 for a derived root)."""
    index: dict[tuple, int] = {}
    parent, offset, sigma, child, members = [], [], [], [], []
    for g in genomes:
        kids = g.children if g.children is not None else (derived.NOT_DERIVED,) * len(g)
        root = derived.NOT_DERIVED if g.children is None else 0
        key = (NO_PARENT, g.init, root)
        node = index.get(key)
        if node is None:
            node = index[key] = len(parent)
            parent.append(NO_PARENT), offset.append(g.init), sigma.append(0.0), child.append(root)
        for o, s, j in zip(g.offsets, g.sigmas, kids):
            key = (node, o, s, j)
            nxt = index.get(key)
            if nxt is None:
                nxt = index[key] = len(parent)
                parent.append(node), offset.append(o), sigma.append(s), child.append(j)
            node = nxt
        members.append(node)
    return (np.asarray(parent, "<u4"), np.asarray(offset, "<u4"), np.asarray(sigma, "<f4"), np.asarray(child, "<u4"),
            np.asarray(members, "<u4"))


def dumps_population(pf: PopulationFile, deflate: bool = True) -> bytes:
    """The bytes of a population file."""
    parent, offset, sigma, child, members = _forest(pf.genomes)
    columns = [("node_parent", parent), ("node_offset", offset), ("node_sigma", sigma), ("members", members)]
    if (child != derived.NOT_DERIVED).any():
        columns.append(("node_child", child))
    arrays, body = [], []
    for name, a in columns:
        arrays.append({"name": name, "dtype": a.dtype.str, "shape": list(a.shape)})
        body.append(a.tobytes())
    for name, a in pf.arrays.items():
        a = np.ascontiguousarray(a)
        dt = a.dtype.newbyteorder("<").str.replace("|", "<")  # numpy spells one-byte types "|u1"
        if dt not in DTYPES:
            raise ValueError(f"array {_short(name)}: dtype {a.dtype} cannot be stored")
        arrays.append({"name": name, "dtype": dt, "shape": list(a.shape)})
        body.append(a.astype(dt).tobytes())
    header = _common_header(pf.noise, pf.arch, pf.env, pf.meta, pf.obs_mean, pf.obs_std, arrays, body)
    header["arrays"] = arrays
    if pf.state:
        header["state"] = pf.state
    return _assemble(KIND_POPULATION, header, body, deflate)


def write(path, obj: GenomeFile | PopulationFile, **kw) -> bytes:
    """Write a genome or population file atomically; returns the bytes written."""
    data = dumps_genome(obj, **kw) if isinstance(obj, GenomeFile) else dumps_population(obj, **kw)
    write_atomic(path, data)
    return data


# --- reading ---------------------------------------------------------------
# Phases follow the spec's error order: preamble, checksum, header (deflate,
# UTF-8, JSON, schema, sigma runs), architecture, body, trailing bytes.

SEED_DTYPES = ("<u4",) + tuple(f"bits:{k}" for k in range(1, 33))
HEX_DIGITS = frozenset("0123456789abcdef")


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _dtype_ok(dtype) -> bool:
    if not isinstance(dtype, str):
        return False
    if dtype in DTYPES:
        return True
    kind, _, k = dtype.partition(":")
    return kind == "bits" and k.isascii() and k.isdigit() and str(int(k)) == k and 1 <= int(k) <= 32


def _short(x, limit: int = 120) -> str:
    """`repr(x)` cut to `limit` characters, for quoting a bad header value in one line."""
    r = repr(x)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def _no_constant(name):
    raise ValueError(f"{name} is not allowed")


def _parse_header(raw: bytes, kind: int) -> dict:
    try:
        header = json.loads(raw.decode("utf-8"), parse_constant=_no_constant)
    except UnicodeDecodeError as e:
        raise DgaHeaderError(f"header is not UTF-8 ({e.reason} at byte {e.start})") from None
    except RecursionError:
        raise DgaHeaderError("header JSON is nested too deeply to be a .dga header") from None
    except ValueError as e:
        raise DgaHeaderError(f"header is not valid JSON ({e})") from None
    if not isinstance(header, dict):
        raise DgaHeaderError(f"header must be a JSON object, got {type(header).__name__}")
    unknown = set(header) - TOP_KEYS[kind]
    if unknown:
        raise DgaHeaderError(f"header has unknown keys {_short(sorted(unknown))} (rule: a new key is a new version)")
    required = {"format", "noise", "arch", "env", "arrays"} | ({"sigmas"} if kind == KIND_GENOME else set())
    missing = required - set(header)
    if missing:
        raise DgaHeaderError(f"header lacks required keys {sorted(missing)}")
    if header["format"] != "dga/1":
        raise DgaHeaderError(f"header format must be 'dga/1', got {_short(header['format'])}")
    return header


def _declarations(header: dict) -> list[tuple[str, str, tuple[int, ...], int]]:
    """The declared arrays as (name, dtype, shape, bytes), in body order."""
    arrays = header["arrays"]
    if not isinstance(arrays, list):
        raise DgaHeaderError("header 'arrays' must be a list")
    out, names = [], set()
    for a in arrays:
        ok = (
            isinstance(a, dict)
            and set(a) == {"name", "dtype", "shape"}
            and isinstance(a["name"], str)
            and _dtype_ok(a["dtype"])
            and isinstance(a["shape"], list)
            and all(_is_int(x) and x >= 0 for x in a["shape"])
        )
        if not ok:
            raise DgaHeaderError(f"array declaration {_short(a)} is malformed (see formats/dga.md, Body)")
        if a["name"] in names:
            raise DgaHeaderError(f"array {_short(a['name'])} is declared twice (rule: names MUST be unique)")
        names.add(a["name"])
        out.append((a["name"], a["dtype"], tuple(a["shape"]), _array_size(a["dtype"], a["shape"])))
    return out


def _noise(d) -> NoiseIdentity:
    ok = (
        isinstance(d, dict)
        and set(d) == {"generator", "seed", "length", "sha256"}
        and isinstance(d["generator"], str)
        and _is_int(d["seed"]) and 0 <= d["seed"] < 2**32
        and _is_int(d["length"]) and 1 <= d["length"] <= 2**32
        and isinstance(d["sha256"], str) and len(d["sha256"]) == 64 and set(d["sha256"]) <= HEX_DIGITS
    )
    if not ok:
        raise DgaHeaderError(
            f"noise identity {_short(d)} is malformed: it needs generator (str), seed (int in [0, 2^32)),"
            " length (int in [1, 2^32]) and sha256 (64 lowercase hex digits)"
        )
    return NoiseIdentity(d["generator"], d["seed"], d["length"], d["sha256"])


def _check_header(header: dict) -> NoiseIdentity:
    """Schema checks on everything but the architecture; returns the noise identity."""
    noise = _noise(header["noise"])
    env = header["env"]
    if not (isinstance(env, dict) and isinstance(env.get("id"), str) and isinstance(env.get("profile"), str)):
        raise DgaHeaderError(f"env must be an object with string 'id' and 'profile', got {_short(env)}")
    for key in ("meta", "state"):
        if key in header and not isinstance(header[key], dict):
            raise DgaHeaderError(f"{key} must be a JSON object, got {type(header[key]).__name__}")
    if "derived" in header:
        _rice_k(header["derived"])  # the schema; the Rice stream itself is body
    if "obs_norm" in header:
        norm = header["obs_norm"]
        if not (isinstance(norm, dict) and set(norm) == {"mean", "std"} and all(isinstance(v, str) for v in norm.values())):
            raise DgaHeaderError(f"obs_norm must be {{'mean': array name, 'std': array name}}, got {_short(norm)}")
    return noise


def _rice_k(d) -> int:
    """The Rice parameter of a valid `derived` header value."""
    ok = isinstance(d, dict) and set(d) == {"chain", "code"} and d["chain"] == DERIVED_CHAIN
    k = rice_k(d["code"]) if ok else None
    if k is None:
        raise DgaHeaderError(f"derived must be {{'chain': {DERIVED_CHAIN!r}, 'code': 'rice:K'}} with K in [0, 31],"
                             f" got {_short(d)}")
    return k


def _sigma_runs(header: dict, decls, is_derived: bool) -> list[tuple[int, float]]:
    """The sigma runs as (count, float32 sigma), checked against the declared seed count."""
    runs = header["sigmas"]
    rule = "sigmas must be a list of [count >= 1, finite float32 number] runs"
    if not isinstance(runs, list):
        raise DgaHeaderError(rule)
    total, out = 0, []
    for run in runs:
        if not (isinstance(run, list) and len(run) == 2 and _is_int(run[0]) and run[0] >= 1):
            raise DgaHeaderError(f"{rule}; got run {_short(run)}")
        s = run[1]
        if not (isinstance(s, (int, float)) and not isinstance(s, bool)):
            raise DgaHeaderError(f"{rule}; got run {_short(run)}")
        with np.errstate(over="ignore"):
            v = f32(float(s)) if abs(s) < 1e300 else math.inf
        if not math.isfinite(v):
            raise DgaHeaderError(f"{rule}; sigma {_short(s)} is not a finite float32")
        total += run[0]
        out.append((run[0], v))
    seeds = [d for d in decls if d[0] == "seeds"]
    if seeds and not is_derived and len(seeds[0][2]) == 1 and seeds[0][2][0] >= 1 and total != seeds[0][2][0] - 1:
        raise DgaHeaderError(
            f"sigma runs cover {total:,} mutations but the genome has {seeds[0][2][0] - 1:,}"
            " (rule: counts sum to the number of mutations)"
        )
    return out


def _split_body(decls, body: memoryview) -> tuple[dict[str, tuple[str, tuple, memoryview]], int]:
    """Each declared array's bytes; also the number of body bytes they use."""
    out, pos = {}, 0
    for name, dtype, shape, size in decls:
        if size > len(body) - pos:
            raise DgaBodyError(f"array {_short(name)} needs {size:,} bytes but only {len(body) - pos:,} remain in the body")
        out[name] = (dtype, shape, body[pos : pos + size])
        pos += size
    return out, pos


def _array(parts, name: str, dtypes: tuple, ndim: int | None = None) -> np.ndarray:
    if name not in parts:
        raise DgaBodyError(f"required array {_short(name)} is missing")
    dtype, shape, data = parts[name]
    if dtype not in dtypes:
        raise DgaBodyError(f"array {_short(name)} must have dtype in {dtypes}, got {_short(dtype)}")
    if ndim is not None and len(shape) != ndim:
        raise DgaBodyError(f"array {_short(name)} must have {ndim} dimension(s), got shape {list(shape)}")
    if dtype.startswith("bits:"):
        return unpack_bits(bytes(data), int(dtype[5:]), math.prod(shape)).reshape(shape)
    a = np.frombuffer(data, dtype=dtype).reshape(shape)
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise DgaBodyError(f"array {_short(name)} holds non-finite floats (rule: floats MUST be finite)")
    return a


def _obs_norm(header, parts, arch: Architecture):
    if "obs_norm" not in header:
        return None, None
    norm = header["obs_norm"]
    mean = _array(parts, norm["mean"], ("<f8",), 1).copy()
    std = _array(parts, norm["std"], ("<f8",), 1).copy()
    if mean.shape != std.shape or (len(arch.input_shape) == 1 and mean.shape != arch.input_shape):
        raise DgaBodyError(f"obs_norm arrays have shape {mean.shape}/{std.shape}, input is {arch.input_shape}")
    return mean, std


def loads(data: bytes, path: str | None = None) -> GenomeFile | PopulationFile:
    """Parse a .dga file's bytes; raises one DgaError subclass per defect (formats/dga.md)."""
    try:
        return _loads(memoryview(data))
    except DgaError as e:
        if path and e.path is None:
            raise type(e)(str(e), path) from None
        raise


def _loads(data: memoryview) -> GenomeFile | PopulationFile:
    n = len(data)
    if n < PREAMBLE.size + DIGEST:
        raise DgaTruncatedError(f"file is {n} bytes, shorter than the 48-byte minimum (truncated)")
    magic, version, kind, flags, hlen = PREAMBLE.unpack_from(data)
    if magic != MAGIC:
        raise DgaBadMagicError(f"not a .dga file: starts with {bytes(magic)!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise DgaUnsupportedVersionError(f"format version {version} is not supported (this deepga reads version 1); upgrade deepga")
    if kind not in (KIND_GENOME, KIND_POPULATION):
        raise DgaUnknownKindError(f"container kind {kind} is unknown (1 = genome, 2 = population)")
    if flags & ~FLAG_DEFLATE:
        raise DgaBadFlagsError(f"flags byte is {flags:#04x}; only bit 0 (deflate) may be set")
    if hlen > MAX_HEADER:
        raise DgaHeaderTooLargeError(f"declared header of {hlen:,} bytes exceeds the 1 MiB cap")
    if n < PREAMBLE.size + hlen + DIGEST:
        raise DgaTruncatedError(f"file is {n:,} bytes but its header alone needs {PREAMBLE.size + hlen + DIGEST:,} (truncated)")
    if hashlib.sha256(data[: n - DIGEST]).digest() != bytes(data[n - DIGEST :]):
        raise DgaChecksumError("SHA-256 checksum does not match: the file is corrupt or truncated")
    raw = bytes(data[PREAMBLE.size : PREAMBLE.size + hlen])
    if flags & FLAG_DEFLATE:
        raw = inflate(raw, MAX_HEADER)
    header = _parse_header(raw, kind)
    decls = _declarations(header)
    noise = _check_header(header)
    runs = _sigma_runs(header, decls, "derived" in header) if kind == KIND_GENOME else None
    if not isinstance(header["arch"], dict):
        raise DgaArchitectureError("architecture description must be a JSON object")
    arch = Architecture.from_json(header["arch"])
    body = data[PREAMBLE.size + hlen : n - DIGEST]
    parts, used = _split_body(decls, body)
    mean, std = _obs_norm(header, parts, arch)
    env, meta = header["env"], header.get("meta", {})
    norm_names = set(header.get("obs_norm", {}).values())
    if kind == KIND_GENOME:
        genome = _genome(header, parts, runs, norm_names, noise, arch)
        result = GenomeFile(genome, noise, arch, env, mean, std, meta)
    else:
        result = _population(parts, norm_names, noise, arch, env, header.get("state", {}), mean, std, meta)
    if used != len(body):
        raise DgaTrailingBytesError(f"{len(body) - used:,} bytes follow the declared arrays (rule: no trailing bytes)")
    return result


def _genome(header, parts, runs, norm_names, noise: NoiseIdentity, arch: Architecture) -> Genome:
    seeds = _array(parts, "seeds", SEED_DTYPES, 1)
    if seeds.shape[0] < 1:
        raise DgaBodyError("seeds array is empty: it must hold at least the init offset")
    is_derived = "derived" in header
    extra = set(parts) - {"seeds"} - ({"children"} if is_derived else set()) - norm_names
    if extra:
        allowed = "seeds, children" if is_derived else "seeds"
        raise DgaBodyError(f"genome file declares unexpected arrays {_short(sorted(extra))} (only {allowed} and obs_norm's)")
    if not is_derived:
        seeds = seeds.tolist()  # the body holds them, so the runs (which sum to their count) are small too
        return Genome(seeds[0], tuple(seeds[1:]), tuple(v for count, v in runs for _ in range(count)))
    if seeds.shape[0] != 1:
        raise DgaBodyError(f"a derived genome's seeds array holds the init offset alone, got {seeds.shape[0]:,} seeds")
    coded = bytes(_array(parts, "children", ("<u1",), 1))
    count = sum(c for c, _ in runs)  # bounded by the Rice stream before anything is expanded
    children = rice_decode(coded, _rice_k(header["derived"]), count)
    modulus = derived.modulus(noise.length, arch.n_params)
    if modulus < 1:
        raise DgaSeedRangeError(f"the network has {arch.n_params:,} parameters but the noise table only"
                                f" {noise.length:,} values, so no offset can be derived")
    init = int(seeds[0])
    sigmas = tuple(v for c, v in runs for _ in range(c))
    return Genome(init, derived.offsets(init, children, modulus), sigmas, tuple(children))


def _population(parts, norm_names, noise, arch, env, state, mean, std, meta) -> PopulationFile:
    parent = _array(parts, "node_parent", ("<u4",), 1)
    offset = _array(parts, "node_offset", ("<u4",), 1)
    sigma = _array(parts, "node_sigma", ("<f4",), 1)
    members = _array(parts, "members", ("<u4",), 1)
    if not (len(parent) == len(offset) == len(sigma)):
        raise DgaBodyError(f"node arrays differ in length ({len(parent)}, {len(offset)}, {len(sigma)})")
    if members.size and int(members.max()) >= len(parent):
        raise DgaBodyError(f"a member points at node {int(members.max())} of {len(parent)}")
    idx = np.arange(len(parent), dtype=np.int64)
    roots = parent == NO_PARENT
    bad = ~roots & (parent.astype(np.int64) >= idx)
    if bad.any():
        i = int(np.argmax(bad))
        raise DgaBodyError(f"node {i} has parent {int(parent[i])}, not an earlier node (rule: parents come first)")
    if (sigma[roots] != 0).any():
        i = int(np.argmax(roots & (sigma != 0)))
        raise DgaBodyError(f"root node {i} has sigma {float(sigma[i])}; a root's node_sigma MUST be 0")
    par, off, sig = parent.tolist(), offset.tolist(), sigma.tolist()
    child, is_derived = _node_children(parts, par, off, noise, arch)
    memo: dict[int, Genome] = {}
    for m in members.tolist():
        if m not in memo:
            path, node = [], m
            while par[node] != NO_PARENT:
                path.append(node)
                node = par[node]
            path.reverse()
            kids = tuple(child[i] for i in path) if is_derived[m] else None
            memo[m] = Genome(off[node], tuple(off[i] for i in path), tuple(sig[i] for i in path), kids)
    taken = {"node_parent", "node_offset", "node_sigma", "node_child", "members"} | norm_names
    extra = {k: _array(parts, k, tuple(DTYPES) + SEED_DTYPES[1:]).copy() for k in parts if k not in taken}
    genomes = tuple(memo[m] for m in members.tolist())
    return PopulationFile(genomes, noise, arch, env, state, extra, mean, std, meta)


def _node_children(parts, par: list, off: list, noise: NoiseIdentity, arch: Architecture) -> tuple[list, list]:
    """Each node's child index and whether it is derived, checked against its offset (dga.md, kind 2)."""
    if "node_child" not in parts:
        return [], [False] * len(par)
    child = _array(parts, "node_child", ("<u4",), 1).tolist()
    if len(child) != len(par):
        raise DgaBodyError(f"node_child has {len(child)} entries for {len(par)} nodes")
    modulus = derived.modulus(noise.length, arch.n_params)
    if modulus < 1 and any(j != derived.NOT_DERIVED for j in child):
        raise DgaSeedRangeError(f"the network has {arch.n_params:,} parameters but the noise table only"
                                f" {noise.length:,} values, so no offset can be derived")
    try:
        return child, derived.forest(par, off, child, modulus)
    except ValueError as e:
        raise DgaBodyError(str(e)) from None


def expect_genome(obj: GenomeFile | PopulationFile, path: str | None = None) -> GenomeFile:
    """`obj` if it is a genome file; a population file is an error naming the fix."""
    if not isinstance(obj, GenomeFile):
        raise DgaUnknownKindError(
            "this is a population checkpoint (kind 2), not a genome (kind 1); use a genome file such as the run's"
            " elite.dga or best.dga", path
        )
    return obj


def read(path) -> GenomeFile | PopulationFile:
    """Read and validate a .dga file."""
    path = Path(path)
    return loads(path.read_bytes(), str(path))


def read_genome(path) -> GenomeFile:
    """Read a genome file (kind 1); a population file is an error naming the fix."""
    return expect_genome(read(path), str(path))
