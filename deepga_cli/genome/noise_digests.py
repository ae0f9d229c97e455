"""How a noise table's bytes are checked: xxh3-128 digests of fixed-size blocks.

`build` feeds the table through a `BlockHasher` as it writes it and records
the digests in the table's ``.json``; `NoiseTable` hashes a block again the
first time a process reads it and compares.  The probe hash (64 blocks of
4 KiB) is what an older deepga checked at open; it is still written so that
such a deepga can read a newer cache.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import xxhash

# Bytes per verified block: 954 digests (30 KB of JSON) for the paper's 1 GB table, and a 4M-value
# window (the paper's Atari net) spans 16-17 of them, so a short genome verifies little more than it reads.
BLOCK_BYTES = 1 << 20
BLOCK_HASH = "xxh3_128"
DIGEST_BYTES = 16
PROBES = 64
PROBE_BYTES = 4096


class BlockHasher:
    """The xxh3-128 digests of consecutive `block_bytes` pieces of a stream fed in chunks of any size."""

    def __init__(self, block_bytes: int = BLOCK_BYTES):
        self.block_bytes, self._h, self._filled, self._digests = block_bytes, xxhash.xxh3_128(), 0, []

    def update(self, data) -> None:
        view = memoryview(data).cast("B")
        while len(view):
            take = min(self.block_bytes - self._filled, len(view))
            self._h.update(view[:take])
            self._filled, view = self._filled + take, view[take:]
            if self._filled == self.block_bytes:
                self._digests.append(self._h.digest())
                self._h.reset()
                self._filled = 0

    def digests(self) -> bytes:
        """All digests, the last (partial) block included."""
        tail = [self._h.digest()] if self._filled else []
        return b"".join(self._digests + tail)


def block_digests(data: np.ndarray, block_bytes: int = BLOCK_BYTES) -> bytes:
    """The block digests of a table's values (little-endian float32), concatenated."""
    raw = np.ascontiguousarray(data, dtype="<f4").view(np.uint8)
    return b"".join(xxhash.xxh3_128_digest(raw[i : i + block_bytes]) for i in range(0, raw.size, block_bytes))


def probe_offsets(nbytes: int) -> list[int]:
    """Where the 64 probe blocks of a table of `nbytes` start."""
    if nbytes <= PROBES * PROBE_BYTES:
        return list(range(0, nbytes, PROBE_BYTES))
    step = (nbytes - PROBE_BYTES) // (PROBES - 1)
    return [i * step for i in range(PROBES)]


def probe_hash(path: Path, nbytes: int) -> str:
    """SHA-256 of the probe blocks of the table file at `path`."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for off in probe_offsets(nbytes):
            f.seek(off)
            h.update(f.read(PROBE_BYTES))
    return h.hexdigest()
