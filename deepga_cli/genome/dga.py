"""Reader and writer of the `.dga` format v1 (specified in ``formats/dga.md``).

A genome file (kind 1) holds one genome with its noise table identity,
architecture, environment and provenance; a population file (kind 2) holds
many genomes as a forest of shared mutation nodes plus the training loop's
state, for exact resume.  A derived genome (paper SI, smaller seeds) is
stored as its child indices and read back with its offsets recomputed;
`compress` writes the smallest file that decodes to the same weights.  Every
way a file can be wrong raises its own `DgaError` subclass (the schema rules
are in `dga_schema`); nothing here executes code from a file.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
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
    sigma_json,
)
from deepga_cli.genome.dga_schema import (
    DERIVED_CHAIN,
    DIGEST,
    DTYPES,
    FLAG_DEFLATE,
    KIND_GENOME,
    KIND_POPULATION,
    MAGIC,
    MAX_HEADER,
    NO_PARENT,
    PREAMBLE,
    SEED_DTYPES,
    VERSION,
    array_declarations,
    body_array,
    check_header,
    header_sigma_runs,
    obs_norm_arrays,
    parse_header,
    rice_param,
    short,
    split_body,
)
from deepga_cli.genome.genome import Genome, expand_runs, sigma_runs
from deepga_cli.genome.members import Members
from deepga_cli.genome.noise import NoiseIdentity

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

    genomes: Sequence[Genome]  # a tuple, or `Members` (built on demand) when read from a file
    noise: NoiseIdentity
    arch: Architecture
    env: dict
    state: dict = field(default_factory=dict)
    arrays: dict = field(default_factory=dict)  # extra named arrays, e.g. "fitness"
    obs_mean: np.ndarray | None = None
    obs_std: np.ndarray | None = None
    meta: dict = field(default_factory=dict)


# --- helpers ---------------------------------------------------------------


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
        if len(arch.input_shape) != 1 or not (np.asarray(obs_std) > 0).all():
            raise ValueError("obs_norm is for vector inputs, with every std > 0 (formats/dga.md, Body)")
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
            raise ValueError(f"array {short(name)}: dtype {a.dtype} cannot be stored")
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
# UTF-8, JSON, schema, sigma runs), architecture, body, trailing bytes; the
# schema rules are in `dga_schema`.

def loads(data: bytes, path: str | None = None) -> GenomeFile | PopulationFile:
    """Parse a .dga file's bytes; raises one DgaError subclass per defect (formats/dga.md)."""
    try:
        return _loads(memoryview(data))
    except DgaError as e:
        if path and e.path is None:
            raise type(e)(str(e), path) from None
        raise


# What a file given in place of a genome usually is: deepga's own exports (the fix is to give the .dga they came from).
_OTHER_FORMATS = ((b"\x89HDF\r\n\x1a\n", "an HDF5 file (a `deepga decode` weights export?)"),
                  (b"PK\x03\x04", "a zip archive (a .npz or .pt weights export?)"))


def _bad_magic(magic: bytes) -> DgaBadMagicError:
    what = next((name for start, name in _OTHER_FORMATS if magic.startswith(start)), None)
    if what is None:
        return DgaBadMagicError(f"not a .dga file: starts with {magic!r}, expected {MAGIC!r}")
    return DgaBadMagicError(f"not a .dga file but {what}; give the .dga genome (a run's best.dga or elite.dga)")


def _loads(data: memoryview) -> GenomeFile | PopulationFile:
    n = len(data)
    if n < PREAMBLE.size + DIGEST:
        raise DgaTruncatedError(f"file is {n} bytes, shorter than the 48-byte minimum (truncated)")
    magic, version, kind, flags, hlen = PREAMBLE.unpack_from(data)
    if magic != MAGIC:
        raise _bad_magic(bytes(magic))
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
    header = parse_header(raw, kind)
    decls = array_declarations(header)
    noise = check_header(header)
    runs = header_sigma_runs(header, decls, "derived" in header) if kind == KIND_GENOME else None
    if not isinstance(header["arch"], dict):
        raise DgaArchitectureError("architecture description must be a JSON object")
    arch = Architecture.from_json(header["arch"])
    body = data[PREAMBLE.size + hlen : n - DIGEST]
    parts, used = split_body(decls, body)
    mean, std = obs_norm_arrays(header, parts, arch)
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
    seeds = body_array(parts, "seeds", SEED_DTYPES, 1)
    if seeds.shape[0] < 1:
        raise DgaBodyError("seeds array is empty: it must hold at least the init offset")
    is_derived = "derived" in header
    extra = set(parts) - {"seeds"} - ({"children"} if is_derived else set()) - norm_names
    if extra:
        allowed = "seeds, children" if is_derived else "seeds"
        raise DgaBodyError(f"genome file declares unexpected arrays {short(sorted(extra))} (only {allowed} and obs_norm's)")
    if not is_derived:
        seeds = seeds.tolist()  # the body holds them, so the runs (which sum to their count) are small too
        return Genome(seeds[0], tuple(seeds[1:]), expand_runs(runs))
    if seeds.shape[0] != 1:
        raise DgaBodyError(f"a derived genome's seeds array holds the init offset alone, got {seeds.shape[0]:,} seeds")
    coded = bytes(body_array(parts, "children", ("<u1",), 1))
    count = sum(c for c, _ in runs)  # bounded by the Rice stream before anything is expanded
    children = rice_decode(coded, rice_param(header["derived"]), count)
    modulus = derived.modulus(noise.length, arch.n_params)
    if modulus < 1:
        raise DgaSeedRangeError(f"the network has {arch.n_params:,} parameters but the noise table only"
                                f" {noise.length:,} values, so no offset can be derived")
    init = int(seeds[0])
    sigmas = expand_runs(runs)
    return Genome(init, derived.offsets(init, children, modulus), sigmas, tuple(children))


def _population(parts, norm_names, noise, arch, env, state, mean, std, meta) -> PopulationFile:
    parent = body_array(parts, "node_parent", ("<u4",), 1)
    offset = body_array(parts, "node_offset", ("<u4",), 1)
    sigma = body_array(parts, "node_sigma", ("<f4",), 1)
    members = body_array(parts, "members", ("<u4",), 1)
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
    taken = {"node_parent", "node_offset", "node_sigma", "node_child", "members"} | norm_names
    extra = {k: body_array(parts, k, tuple(DTYPES) + SEED_DTYPES[1:]).copy() for k in parts if k not in taken}
    par, off, sig = parent.tolist(), offset.tolist(), sigma.tolist()
    child, is_derived = _node_children(parts, par, off, noise, arch)
    genomes = Members(par, off, sig, child, is_derived, members.tolist())
    return PopulationFile(genomes, noise, arch, env, state, extra, mean, std, meta)


def _node_children(parts, par: list, off: list, noise: NoiseIdentity, arch: Architecture) -> tuple[list, list]:
    """Each node's child index and whether it is derived, checked against its offset (dga.md, kind 2)."""
    if "node_child" not in parts:
        return [], [False] * len(par)
    child = body_array(parts, "node_child", ("<u4",), 1).tolist()
    if len(child) != len(par):
        raise DgaBodyError(f"node_child has {len(child)} entries for {len(par)} nodes")
    modulus = derived.modulus(noise.length, arch.n_params)
    try:
        is_derived = derived.forest(par, off, child, None)  # the structure: body errors come first
        if modulus < 1 and any(is_derived):
            raise DgaSeedRangeError(f"the network has {arch.n_params:,} parameters but the noise table only"
                                    f" {noise.length:,} values, so no offset can be derived")
        return child, derived.forest(par, off, child, modulus) if any(is_derived) else is_derived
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
