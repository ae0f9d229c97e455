"""Byte-level encodings of the `.dga` format: canonical JSON, float32 sigmas, bit-packed seeds,
the Rice code of derived child indices and the header's preset deflate dictionary D1.

See ``formats/dga.md`` (Header, Body, Derived genomes, Header dictionary). Pure functions, no file access.
"""

from __future__ import annotations

import json
import zlib

import numpy as np

from deepga_cli.errors import DgaBodyError, DgaHeaderError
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
    return _bit_fields(data, np.arange(count, dtype=np.int64) * bits, bits)  # element j starts at bit j*K


def _bit_fields(data: bytes, starts: np.ndarray, width: int) -> np.ndarray:
    """The `width` bits (LSB first, width <= 56) of `data` from each bit offset in `starts`, as uint64.

    One gather of the little-endian 64-bit word at each field's first byte (`width` + a shift of <= 7 bits).
    """
    buf = np.frombuffer(bytes(data) + bytes(8), dtype=np.uint8)
    words = np.ndarray((len(buf) - 7,), dtype="<u8", buffer=buf, strides=(1,)).copy()  # the word at every byte
    starts = np.asarray(starts, dtype=np.int64)
    return (words[starts >> 3] >> (starts & 7).view(np.uint64)) & np.uint64((1 << width) - 1)


# --- the Rice code of derived child indices (formats/dga.md, "The Rice code of children") ---

RICE_MAX_K = 31
RICE_LIMIT = 0xFFFFFFFF  # indices are below this (the value itself is reserved)


def rice_k(code) -> int | None:
    """K of a ``"rice:K"`` code string (0 <= K <= 31, no leading zeros), else None."""
    k = code[5:] if isinstance(code, str) and code.startswith("rice:") else ""
    return int(k) if k.isascii() and k.isdigit() and str(int(k)) == k and int(k) <= RICE_MAX_K else None


def rice_bits(values, k: int) -> int:
    """Bits of the Rice code of `values` with parameter `k` (before padding)."""
    v = np.asarray(values, dtype=np.uint64)
    return int((v >> np.uint64(k)).sum()) + v.size * (k + 1)


def rice_best_k(values) -> int:
    """The parameter that codes `values` in the fewest bits; the smallest on a tie."""
    sizes = [rice_bits(values, k) for k in range(RICE_MAX_K + 1)]
    return sizes.index(min(sizes))


def rice_encode(values, k: int) -> bytes:
    """Each value as ``v >> k`` one-bits, a zero-bit and its `k` low bits (LSB first), packed LSB-first."""
    v = np.asarray(values, dtype=np.uint64)
    q = (v >> np.uint64(k)).astype(np.int64)
    start = np.concatenate(([0], np.cumsum(q + 1 + k)))[:-1].astype(np.int64)  # where each code begins
    bits = np.zeros(int(q.sum()) + v.size * (k + 1), dtype=np.uint8)
    # the unary parts: q[i] ones from start[i]
    run_start = np.repeat(start - (np.cumsum(q) - q), q)
    bits[run_start + np.arange(int(q.sum()))] = 1
    for b in range(k):  # the remainders, bit b of each value
        bits[start + q + 1 + b] = ((v >> np.uint64(b)) & np.uint64(1)).astype(np.uint8)
    return np.packbits(bits, bitorder="little").tobytes()


def rice_decode(data: bytes, k: int, count: int) -> list[int]:
    """Inverse of `rice_encode`; raises DgaBodyError unless `data` holds exactly `count` codes.

    Linear in the stream: a code ends at the first zero bit at or after its start and the next one
    starts `k` bits later, so "the zero that ends the next code" is a table over the zero bits, and
    the zeros that end the `count` codes are its orbit from the first zero. The orbit is found in
    two levels, without a Python step per code: the table composed with itself 2^d times (d numpy
    gathers) gives every 2^d-th end, one Python step each, and 2^d - 1 gathers from those fill in
    the rest.
    """
    n_bits = len(data) * 8
    if count * (k + 1) > n_bits:
        raise DgaBodyError(f"children array of {len(data):,} bytes cannot hold {count:,} Rice codes with K = {k}")
    bits = np.unpackbits(np.frombuffer(data, dtype=np.uint8), bitorder="little")
    if count == 0:
        pos = 0
    else:
        is_zero = bits == 0
        index = np.int32 if n_bits < 2**31 - 64 else np.int64  # half the memory traffic of the gathers
        zeros = np.flatnonzero(is_zero).astype(index)
        n_zeros = len(zeros)
        before = np.zeros(n_bits + 1, dtype=index)  # zero bits before bit b
        np.cumsum(is_zero, dtype=index, out=before[1:])
        step = np.append(before[np.minimum(zeros + (1 + k), n_bits)], index(n_zeros))  # n_zeros: no zero left
        ends = _orbit(step, count)  # index (among the zeros) of the zero ending code 1, 2, ...
        complete = int(np.searchsorted(ends, n_zeros))  # codes found before the stream ran out of zeros
        end_bits = zeros[ends[:complete]]
        if complete and int(end_bits[-1]) + 1 + k > n_bits:
            complete -= 1  # the stream ends inside the last code's remainder
            end_bits = end_bits[:complete]
        end_bits = end_bits.astype(np.int64)
        starts = np.concatenate(([0], end_bits[:-1] + 1 + k))[:complete]
        quotients = (end_bits - starts).astype(np.uint64)
        first_big = _first_big(data, end_bits, k, quotients)
        if first_big is not None:
            i, value = first_big
            raise DgaBodyError(f"child index {value:,} of mutation {i + 1} is not below {RICE_LIMIT:,}")
        if complete < count:
            raise DgaBodyError(f"children array ends inside the Rice code of mutation {complete + 1} of {count:,}")
        values = (quotients << np.uint64(k)) | _bit_fields(data, end_bits + 1, k)
        pos = int(end_bits[-1]) + 1 + k
    if n_bits - pos >= 8:
        raise DgaBodyError(f"children array has {(n_bits - pos) // 8:,} bytes more than its {count:,} Rice codes need")
    if bits[pos:].any():
        raise DgaBodyError("children array has non-zero padding bits (rule: padding MUST be 0)")
    return values.tolist() if count else []


def _orbit(step: np.ndarray, count: int) -> np.ndarray:
    """``0, step[0], step[step[0]], ...``: the first `count` points of the orbit of 0 (`step` maps its last entry to itself)."""
    d = min(5, (count - 1).bit_length())  # 2^d = 32: a few Python steps per 32 codes, d passes over the table
    jump = step
    for _ in range(d):
        jump = jump[jump]
    lanes = -(-count // (1 << d))
    grid = np.empty((1 << d, lanes), dtype=step.dtype)
    point = 0
    for i in range(lanes):
        grid[0, i] = point
        point = int(jump[point])
    for i in range(1, 1 << d):
        np.take(step, grid[i - 1], out=grid[i])
    return grid.T.ravel()[:count]


def _first_big(data, end_bits, k, quotients) -> tuple[int, int] | None:
    """(mutation index, value) of the first code whose index is 2^32 - 1 or more, else None."""
    big = quotients >= np.uint64(RICE_LIMIT >> k)  # below that, (q << k) | low < RICE_LIMIT
    if not big.any():
        return None
    cand = np.flatnonzero(big)
    q = quotients[cand]
    huge = q > np.uint64(RICE_LIMIT)  # q << k could wrap around 2^64: such a value is far too big anyway
    values = (np.where(huge, 0, q) << np.uint64(k)) | _bit_fields(data, end_bits[cand] + 1, k)
    over = np.flatnonzero(huge | (values >= np.uint64(RICE_LIMIT)))
    if not len(over):
        return None
    i = int(cand[over[0]])
    return i, (int(q[over[0]]) << k) | int(values[over[0]] & np.uint64((1 << k) - 1))


# --- the preset deflate dictionary of headers (formats/dga.md, "Header dictionary") ---

D1 = (
    '"arch":{"init":"scaled","input":[348],"layers":[{"act":"tanh","kind":"dense","units":256},{"act"'
    ':"tanh","kind":"dense","units":256},{"act":"linear","kind":"dense","units":17}],"name":"mlp","ou'
    'tput":"continuous","std_hidden":1.0,"std_out":0.1},'
    "\n"
    '"arch":{"init":"scaled","input":[84,84,4],"layers":[{"act":"relu","kernel":8,"kind":"conv","padd'
    'ing":"valid","stride":4,"units":32},{"act":"relu","kernel":4,"kind":"conv","padding":"valid","st'
    'ride":2,"units":64},{"act":"relu","kernel":3,"kind":"conv","padding":"valid","stride":1,"units":'
    '64},{"act":"relu","kind":"dense","units":512},{"act":"linear","kind":"dense","units":18}],"name"'
    ':"nature-dqn","output":"argmax","std_hidden":1.0,"std_out":0.1},'
    "\n"
    '"arrays":[{"dtype":"bits:28","name":"seeds","shape":[1001]},{"dtype":"<f8","name":"obs_mean","sh'
    'ape":[348]},{"dtype":"<f8","name":"obs_std","shape":[348]}],"env":{"id":"Humanoid-v5","profile":'
    '"deepga-v1"},"obs_norm":{"mean":"obs_mean","std":"obs_std"},'
    "\n"
    'ALE/Alien-v5 ALE/Amidar-v5 ALE/Assault-v5 ALE/Asterix-v5 ALE/Asteroids-v5 ALE/Atlantis-v5 ALE/Br'
    'eakout-v5 ALE/Enduro-v5 ALE/Frostbite-v5 ALE/Gravitar-v5 ALE/Kangaroo-v5 ALE/MontezumaRevenge-v5'
    ' ALE/Pong-v5 ALE/Seaquest-v5 ALE/Skiing-v5 ALE/SpaceInvaders-v5 ALE/Venture-v5 ALE/Zaxxon-v5 "pr'
    'ofile":"paper-2018"'
    "\n"
    '"meta":{"algo":"ga","created":"2018-01-01T00:00:00Z","deepga":"0.1.0","fitness":1000.0,"generati'
    'on":1000,"role":"elite","run_id":"0123456789ab"},'
    "\n"
    '{"arch":{"init":"scaled","input":[84,84,4],"layers":[{"act":"relu","kernel":8,"kind":"conv","pad'
    'ding":"same","stride":4,"units":32},{"act":"relu","kernel":4,"kind":"conv","padding":"same","str'
    'ide":2,"units":64},{"act":"relu","kernel":3,"kind":"conv","padding":"same","stride":1,"units":64'
    '},{"act":"relu","kind":"dense","units":512},{"act":"linear","kind":"dense","units":18}],"name":"'
    'atari-large","output":"argmax","std_hidden":1.0,"std_out":0.1},"arrays":[{"dtype":"bits:28","nam'
    'e":"seeds","shape":[1]},{"dtype":"<u1","name":"children","shape":[1000]}],"derived":{"chain":"de'
    'epga-derived-v1","code":"rice:5"},"env":{"id":"ALE/Frostbite-v5","profile":"deepga-v1"},"format"'
    ':"dga/1","noise":{"generator":"numpy.random.RandomState.randn:float32","length":250000000,"seed"'
    ':123,"sha256":"89de6e0b1b4a44ef510ab261ec6484ec6afe9100a6bec7413219454fbb457db2"},"sigmas":[[100'
    '0,0.002]]}'
).encode("ascii")
D1_ID = zlib.adler32(D1)  # 0x4876C447, the DICTID a D1 stream names


def deflate(raw: bytes, dictionary: bool = False) -> bytes:
    """`raw` as one zlib stream at level 9, with the preset dictionary D1 if `dictionary`."""
    if not dictionary:
        return zlib.compress(raw, 9)
    c = zlib.compressobj(9, zdict=D1)
    return c.compress(raw) + c.flush()


def stream_dictionary(stored: bytes) -> int | None:
    """The DICTID a zlib stream asks for, or None (RFC 1950: FLG bit 5, then 4 bytes big-endian)."""
    if len(stored) >= 6 and stored[1] & 0x20:
        return int.from_bytes(stored[2:6], "big")
    return None


def inflate(stored: bytes, limit: int) -> bytes:
    """A deflated header (D1 where the stream asks for it); DgaHeaderError unless one stream of <= `limit` bytes."""
    wanted = stream_dictionary(stored)
    if wanted not in (None, D1_ID):
        raise DgaHeaderError(f"deflated header asks for preset dictionary {wanted:#010x}; the only one is D1"
                             f" ({D1_ID:#010x}): the file was written by a newer deepga, upgrade it")
    try:
        d = zlib.decompressobj(zdict=D1) if wanted else zlib.decompressobj()
        raw = d.decompress(stored, limit + 1)
    except zlib.error as e:
        raise DgaHeaderError(f"deflated header is corrupt ({e})") from None
    if len(raw) > limit or d.unconsumed_tail or not d.eof or d.unused_data:
        raise DgaHeaderError("deflated header does not inflate to one zlib stream of at most 1 MiB")
    return raw
