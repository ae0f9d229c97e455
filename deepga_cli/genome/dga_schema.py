"""The `.dga` v1 layout and the reader's schema rules (``formats/dga.md``).

Constants of the container (magic, preamble, kinds, dtypes, top-level keys)
and the checks a reader applies to a parsed header and to the body's arrays:
array declarations, the noise identity, sigma runs, the derived-seed code,
observation normalisation. Each broken rule raises its own `DgaError`
subclass with a one-line message quoting the bad value; `dga` assembles the
genome or population from what passes.
"""

from __future__ import annotations

import json
import math
import struct

import numpy as np

from deepga_cli.errors import DgaBodyError, DgaHeaderError
from deepga_cli.genome import derived
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.encoding import rice_k, unpack_bits
from deepga_cli.genome.genome import f32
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


def array_size(dtype: str, shape) -> int:
    count = math.prod(shape)
    if dtype in DTYPES:
        return count * DTYPES[dtype]
    k = int(dtype.split(":", 1)[1])
    return -(-count * k // 8)


# --- reading ---------------------------------------------------------------
# Phases follow the spec's error order: preamble, checksum, header (deflate,
# UTF-8, JSON, schema, sigma runs), architecture, body, trailing bytes.

SEED_DTYPES = ("<u4",) + tuple(f"bits:{k}" for k in range(1, 33))
HEX_DIGITS = frozenset("0123456789abcdef")


def is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def dtype_ok(dtype) -> bool:
    if not isinstance(dtype, str):
        return False
    if dtype in DTYPES:
        return True
    kind, _, k = dtype.partition(":")
    return kind == "bits" and k.isascii() and k.isdigit() and str(int(k)) == k and 1 <= int(k) <= 32


def shape_ok(shape: list) -> bool:
    """At most MAX_NDIM entries whose non-zero product is at most MAX_ELEMENTS (checked without big products)."""
    if len(shape) > MAX_NDIM:
        return False
    count = 1
    for x in shape:
        count *= max(x, 1) if x <= MAX_ELEMENTS else MAX_ELEMENTS + 1
        if count > MAX_ELEMENTS:
            return False
    return True


def short(x, limit: int = 120) -> str:
    """`repr(x)` cut to `limit` characters, for quoting a bad header value in one line."""
    r = repr(x)
    return r if len(r) <= limit else r[: limit - 3] + "..."


MAX_NDIM = 64  # dimensions of a declared array (numpy's own limit)
MAX_DIGITS = 4300  # digits of a JSON integer (Python's default int parsing limit, made a rule)
MAX_DEPTH = 64  # levels of nested objects and arrays, the header object being level 1
MAX_ELEMENTS = 1 << 53  # product of a shape's non-zero entries: exact in every JSON reader (I-JSON)


class _JsonRuleError(ValueError):
    """A JSON text that parses but breaks a rule of formats/dga.md (Header, JSON)."""


def _no_constant(name):
    raise _JsonRuleError(f"{name} is not allowed")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _JsonRuleError(f"number {short(text, 40)} overflows a float64")
    return value


def _bounded_int(text: str) -> int:
    if len(text) - text.startswith("-") > MAX_DIGITS:
        raise _JsonRuleError(f"an integer of {len(text) - text.startswith('-'):,} digits is longer than {MAX_DIGITS:,}")
    return int(text)


def _unique_keys(pairs: list) -> dict:
    out = dict(pairs)
    if len(out) != len(pairs):
        seen = set()
        dup = next(k for k, _ in pairs if k in seen or seen.add(k))
        raise _JsonRuleError(f"key {short(dup, 40)} appears twice in one object")
    return out


def _check_tree(value) -> None:
    """Nesting depth and Unicode strings of a parsed header (iterative: no recursion on deep input)."""
    stack = [(value, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, str):
            if not node.isascii():
                try:
                    node.encode("utf-8")
                except UnicodeEncodeError as e:  # a lone surrogate escape ("\ud800") parses but is no text
                    raise _JsonRuleError(f"a string holds the lone surrogate \\u{ord(node[e.start]):04x}"
                                         " (strings MUST be Unicode text)") from None
        elif isinstance(node, (dict, list)):
            if depth > MAX_DEPTH:
                raise _JsonRuleError(f"values nest more than {MAX_DEPTH} levels deep")
            for k, v in node.items() if isinstance(node, dict) else enumerate(node):
                if isinstance(k, str):
                    stack.append((k, depth))
                stack.append((v, depth + 1))


def parse_json(raw: bytes):
    """`raw` as strict JSON (formats/dga.md, "JSON"); DgaHeaderError naming the broken rule."""
    try:
        text = raw.decode("utf-8")
        value = json.loads(text, parse_constant=_no_constant, parse_float=_finite_float, parse_int=_bounded_int,
                           object_pairs_hook=_unique_keys)
        _check_tree(value)
    except UnicodeDecodeError as e:
        raise DgaHeaderError(f"header is not UTF-8 ({e.reason} at byte {e.start})") from None
    except RecursionError:
        raise DgaHeaderError("header JSON is nested too deeply to be a .dga header") from None
    except _JsonRuleError as e:
        raise DgaHeaderError(f"header breaks a JSON rule of formats/dga.md: {e}") from None
    except ValueError as e:
        raise DgaHeaderError(f"header is not valid JSON ({short(str(e), 200)})") from None
    return value


def parse_header(raw: bytes, kind: int) -> dict:
    header = parse_json(raw)
    if not isinstance(header, dict):
        raise DgaHeaderError(f"header must be a JSON object, got {type(header).__name__}")
    unknown = set(header) - TOP_KEYS[kind]
    if unknown:
        raise DgaHeaderError(f"header has unknown keys {short(sorted(unknown))} (rule: a new key is a new version)")
    required = {"format", "noise", "arch", "env", "arrays"} | ({"sigmas"} if kind == KIND_GENOME else set())
    missing = required - set(header)
    if missing:
        raise DgaHeaderError(f"header lacks required keys {sorted(missing)}")
    if header["format"] != "dga/1":
        raise DgaHeaderError(f"header format must be 'dga/1', got {short(header['format'])}")
    return header


def array_declarations(header: dict) -> list[tuple[str, str, tuple[int, ...], int]]:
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
            and dtype_ok(a["dtype"])
            and isinstance(a["shape"], list)
            and all(is_int(x) and x >= 0 for x in a["shape"])
        )
        if not ok:
            raise DgaHeaderError(f"array declaration {short(a)} is malformed (see formats/dga.md, Body)")
        if not shape_ok(a["shape"]):
            raise DgaHeaderError(f"array {short(a['name'])} has shape {short(a['shape'])}: a shape has at most"
                                 f" {MAX_NDIM} entries whose non-zero product is at most 2^53")
        if a["name"] in names:
            raise DgaHeaderError(f"array {short(a['name'])} is declared twice (rule: names MUST be unique)")
        names.add(a["name"])
        out.append((a["name"], a["dtype"], tuple(a["shape"]), array_size(a["dtype"], a["shape"])))
    return out


def noise_identity(d) -> NoiseIdentity:
    ok = (
        isinstance(d, dict)
        and set(d) == {"generator", "seed", "length", "sha256"}
        and isinstance(d["generator"], str)
        and is_int(d["seed"]) and 0 <= d["seed"] < 2**32
        and is_int(d["length"]) and 1 <= d["length"] <= 2**32
        and isinstance(d["sha256"], str) and len(d["sha256"]) == 64 and set(d["sha256"]) <= HEX_DIGITS
    )
    if not ok:
        raise DgaHeaderError(
            f"noise identity {short(d)} is malformed: it needs generator (str), seed (int in [0, 2^32)),"
            " length (int in [1, 2^32]) and sha256 (64 lowercase hex digits)"
        )
    return NoiseIdentity(d["generator"], d["seed"], d["length"], d["sha256"])


def check_header(header: dict) -> NoiseIdentity:
    """Schema checks on everything but the architecture; returns the noise identity."""
    noise = noise_identity(header["noise"])
    env = header["env"]
    if not (isinstance(env, dict) and isinstance(env.get("id"), str) and isinstance(env.get("profile"), str)):
        raise DgaHeaderError(f"env must be an object with string 'id' and 'profile', got {short(env)}")
    for key in ("meta", "state"):
        if key in header and not isinstance(header[key], dict):
            raise DgaHeaderError(f"{key} must be a JSON object, got {type(header[key]).__name__}")
    if "derived" in header:
        rice_param(header["derived"])  # the schema; the Rice stream itself is body
    if "obs_norm" in header:
        norm = header["obs_norm"]
        if not (isinstance(norm, dict) and set(norm) == {"mean", "std"} and all(isinstance(v, str) for v in norm.values())):
            raise DgaHeaderError(f"obs_norm must be {{'mean': array name, 'std': array name}}, got {short(norm)}")
    return noise


def rice_param(d) -> int:
    """The Rice parameter of a valid `derived` header value."""
    ok = isinstance(d, dict) and set(d) == {"chain", "code"} and d["chain"] == DERIVED_CHAIN
    k = rice_k(d["code"]) if ok else None
    if k is None:
        raise DgaHeaderError(f"derived must be {{'chain': {DERIVED_CHAIN!r}, 'code': 'rice:K'}} with K in [0, 31],"
                             f" got {short(d)}")
    return k


def header_sigma_runs(header: dict, decls, is_derived: bool) -> list[tuple[int, float]]:
    """The sigma runs as (count, float32 sigma), checked against the declared seed count."""
    runs = header["sigmas"]
    rule = "sigmas must be a list of [count >= 1, finite float32 number] runs"
    if not isinstance(runs, list):
        raise DgaHeaderError(rule)
    total, out = 0, []
    for run in runs:
        if not (isinstance(run, list) and len(run) == 2 and is_int(run[0]) and run[0] >= 1):
            raise DgaHeaderError(f"{rule}; got run {short(run)}")
        s = run[1]
        if not (isinstance(s, (int, float)) and not isinstance(s, bool)):
            raise DgaHeaderError(f"{rule}; got run {short(run)}")
        with np.errstate(over="ignore"):
            v = f32(float(s)) if abs(s) < 1e300 else math.inf
        if not math.isfinite(v):
            raise DgaHeaderError(f"{rule}; sigma {short(s)} is not a finite float32")
        total += run[0]
        out.append((run[0], v))
    seeds = [d for d in decls if d[0] == "seeds"]
    if seeds and not is_derived and len(seeds[0][2]) == 1 and seeds[0][2][0] >= 1 and total != seeds[0][2][0] - 1:
        raise DgaHeaderError(
            f"sigma runs cover {total:,} mutations but the genome has {seeds[0][2][0] - 1:,}"
            " (rule: counts sum to the number of mutations)"
        )
    return out


def split_body(decls, body: memoryview) -> tuple[dict[str, tuple[str, tuple, memoryview]], int]:
    """Each declared array's bytes; also the number of body bytes they use."""
    out, pos = {}, 0
    for name, dtype, shape, size in decls:
        if size > len(body) - pos:
            raise DgaBodyError(f"array {short(name)} needs {size:,} bytes but only {len(body) - pos:,} remain in the body")
        out[name] = (dtype, shape, body[pos : pos + size])
        pos += size
    return out, pos


def body_array(parts, name: str, dtypes: tuple, ndim: int | None = None) -> np.ndarray:
    if name not in parts:
        raise DgaBodyError(f"required array {short(name)} is missing")
    dtype, shape, data = parts[name]
    if dtype not in dtypes:
        raise DgaBodyError(f"array {short(name)} must have dtype in {dtypes}, got {short(dtype)}")
    if ndim is not None and len(shape) != ndim:
        raise DgaBodyError(f"array {short(name)} must have {ndim} dimension(s), got shape {list(shape)}")
    if dtype.startswith("bits:"):
        return unpack_bits(bytes(data), int(dtype[5:]), math.prod(shape)).reshape(shape)
    a = np.frombuffer(data, dtype=dtype).reshape(shape)
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise DgaBodyError(f"array {short(name)} holds non-finite floats (rule: floats MUST be finite)")
    return a


def obs_norm_arrays(header, parts, arch: Architecture):
    if "obs_norm" not in header:
        return None, None
    norm = header["obs_norm"]
    if len(arch.input_shape) != 1:
        raise DgaBodyError(f"obs_norm is given for the image input {list(arch.input_shape)}; observation"
                           " normalisation is for vector inputs only (rule: formats/dga.md, Body)")
    mean = body_array(parts, norm["mean"], ("<f8",), 1).copy()
    std = body_array(parts, norm["std"], ("<f8",), 1).copy()
    if mean.shape != arch.input_shape or std.shape != arch.input_shape:
        raise DgaBodyError(f"obs_norm arrays have shapes {list(mean.shape)} and {list(std.shape)}; the input"
                           f" {list(arch.input_shape)} needs that shape for each")
    if not (std > 0).all():
        i = int(np.argmax(~(std > 0)))
        raise DgaBodyError(f"obs_norm std[{i}] is {float(std[i])!r}; every std MUST be > 0")
    return mean, std
