"""Byte-level encodings of the `.dga` format: canonical JSON, float32 sigmas, bit-packed seeds.

See ``formats/dga.md`` (Header, Body). Pure functions, no file access.
"""

from __future__ import annotations

import json

import numpy as np

from deepga_cli.errors import DgaBodyError
from deepga_cli.genome.genome import f32


def canonical_json(obj) -> bytes:
    """The writer's JSON: sorted keys, no white space, ASCII, no NaN."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode()


def sigma_json(s: float) -> float:
    """The shortest decimal that reads back to float32 `s` (exact double if that fails)."""
    short = float(np.format_float_positional(np.float32(s), unique=True, trim="-"))
    return short if f32(short) == f32(s) else f32(s)


def pack_bits(values, bits: int) -> bytes:
    """Unsigned `bits`-bit integers packed LSB-first, zero-padded to a byte."""
    v = np.asarray(values, dtype=np.uint64)
    if v.size and int(v.max()) >> bits:
        raise ValueError(f"value {int(v.max())} does not fit in {bits} bits")
    planes = ((v[:, None] >> np.arange(bits, dtype=np.uint64)) & np.uint64(1)).astype(np.uint8)
    return np.packbits(planes.ravel(), bitorder="little").tobytes()


def unpack_bits(data: bytes, bits: int, count: int) -> np.ndarray:
    """Inverse of `pack_bits`; raises DgaBodyError if padding bits are set."""
    tail = count * bits % 8
    if tail and data[-1] >> tail:
        raise DgaBodyError("bit-packed array has non-zero padding bits (rule: padding MUST be 0)")
    # Element j starts at bit j*K: gather the 5 bytes covering it (K <= 32, shift <= 7) into a u64.
    buf = np.frombuffer(bytes(data) + bytes(8), dtype=np.uint8)
    start = np.arange(count, dtype=np.int64) * bits
    first = start >> 3
    word = np.zeros(count, dtype=np.uint64)
    for i in range(5):
        word |= buf[first + i].astype(np.uint64) << np.uint64(8 * i)
    return (word >> (start & 7).astype(np.uint64)) & np.uint64((1 << bits) - 1)
