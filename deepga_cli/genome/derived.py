"""Derived mutation offsets: the SI's smaller-seed encoding (paper SI, "compact encoding").

A seed need only tell apart the offspring of one parent, so here a mutation
stores a small child index and its table offset is derived from the parent's
lineage identity (``formats/dga.md``, Derived genomes)::

    id_0 = SHA-256(b"deepga-derived-v1" || u64le(init) || u64le(modulus))
    id_k = SHA-256(id_{k-1} || u32le(j_k))
    o_k  = u64le(id_k[:8]) mod modulus,   modulus = table length - n_params + 1

Pure functions of bytes and integers; the bias of ``mod`` is below
``modulus / 2^64``.
"""

from __future__ import annotations

import hashlib
import operator
import platform
import struct

import numpy as np

DOMAIN = b"deepga-derived-v1"  # also the `derived.chain` value of a .dga header
NOT_DERIVED = 0xFFFFFFFF  # reserved: a population node without a child index (also "no parent" there)
_ROOT = struct.Struct("<QQ")
_sha256_small = hashlib.sha256
if platform.python_implementation() == "CPython":  # its own SHA-256 in C, without an OpenSSL context per call:
    try:  # ~25% less per mutation (elsewhere, e.g. PyPy, these modules are pure Python: hashlib is faster)
        from _sha256 import sha256 as _sha256_small  # Python 3.11
    except ImportError:  # pragma: no cover - the module's name on 3.12+
        try:
            from _sha2 import sha256 as _sha256_small
        except ImportError:
            pass
_INDEX = struct.Struct("<I")


def modulus(table_length: int, n_params: int) -> int:
    """Offsets a window of `n_params` can take in a table of `table_length`: they lie in [0, modulus)."""
    return table_length - n_params + 1


def check_index(index: int) -> int:
    """`index` as an int, if it is a valid child index (an integer in [0, 2^32 - 1))."""
    try:
        value = operator.index(index)
    except TypeError:
        value = None
    if isinstance(index, bool) or value is None or not 0 <= value < NOT_DERIVED:
        raise ValueError(f"child index must be an int in [0, {NOT_DERIVED - 1:,}], got {index!r}")
    return value


def root(init: int, modulus: int) -> bytes:
    """id_0: the identity of a derived lineage starting at table offset `init`."""
    if not 1 <= modulus < 2**64 or not 0 <= init < 2**64:
        raise ValueError(f"a derived lineage needs 0 <= init < 2^64 and 1 <= modulus < 2^64, got init {init},"
                         f" modulus {modulus} (a modulus below 1: the network is larger than the table)")
    return hashlib.sha256(DOMAIN + _ROOT.pack(init, modulus)).digest()


def step(identity: bytes, index: int) -> bytes:
    """id_k from its parent's id_{k-1} and child index j_k."""
    return hashlib.sha256(identity + _INDEX.pack(index)).digest()


def offset(identity: bytes, modulus: int) -> int:
    """The table offset of the mutation whose lineage identity is `identity`."""
    return int.from_bytes(identity[:8], "little") % modulus


def lineage(init: int, children, modulus: int) -> bytes:
    """id_M of the genome with these child indices."""
    identity = root(init, modulus)
    for j in children:
        identity = step(identity, j)
    return identity


def offsets(init: int, children, modulus: int) -> tuple[int, ...]:
    """The table offsets o_1..o_M of the genome with these child indices, oldest first.

    One SHA-256 per mutation is the whole cost (~0.5 us): the indices are packed once and the
    reduction mod `modulus` is one numpy operation over all the digests.
    """
    packed = np.asarray(children, dtype="<u4").tobytes() if len(children) else b""  # checked indices
    identity, digests, sha = root(init, modulus), bytearray(), _sha256_small
    for (index,) in struct.iter_unpack("4s", packed):
        identity = sha(identity + index).digest()
        digests += identity  # one buffer, not a million bytes objects: a third of the memory touched
    if not digests:
        return ()
    first8 = np.frombuffer(digests, dtype="<u8").reshape(-1, 4)[:, 0]
    return tuple((first8 % np.uint64(modulus)).tolist())


def forest(parents, offsets, children, modulus: int | None) -> list[bool]:
    """Which nodes of a population forest are derived; ValueError where a node breaks the rules.

    A root (parent NOT_DERIVED) with child 0 starts a lineage; a node with a child
    index needs a derived parent, and its offset must be the one its index derives
    (not checked when `modulus` is None: the structure alone).
    """
    lineage: list[bytes | None] = [None] * len(parents)
    for i, (p, j) in enumerate(zip(parents, children)):
        if j == NOT_DERIVED:
            continue
        if p == NOT_DERIVED:
            if j != 0:
                raise ValueError(f"root node {i} has node_child {j}; a root's is 0 (derived) or {NOT_DERIVED}")
            lineage[i] = b"" if modulus is None else root(offsets[i], modulus)
            continue
        if lineage[p] is None:
            raise ValueError(f"node {i} has child index {j} but its parent node {p} is not derived")
        if modulus is None:
            lineage[i] = b""
            continue
        lineage[i] = step(lineage[p], j)
        if offsets[i] != offset(lineage[i], modulus):
            raise ValueError(f"node {i} has offset {offsets[i]:,}, but its child index {j} derives offset"
                             f" {offset(lineage[i], modulus):,}")
    return [x is not None for x in lineage]
