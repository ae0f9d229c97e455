"""The shared Gaussian noise table that every seed indexes (paper Sec. 3.1, SI 7.4).

The default is the paper's own table: ``numpy.random.RandomState(123).randn(
250_000_000)`` cast to float32 (1 GB).  A table of length L is the prefix of
length L of the same stream, so tests use a small one.  A table's identity is
(generator, seed, length) plus the SHA-256 of its little-endian float32 bytes;
genomes record it and are decoded only against the same table.

Tables are built once, in chunks, into a cache folder and memory-mapped
read-only, so that every worker process on a machine shares one copy in the
page cache.  Next to ``<name>.f32`` lies ``<name>.json`` with the identity and
probe hashes: opening checks the size and the probes (milliseconds); `verify`
re-hashes the whole file.
"""

from __future__ import annotations

import hashlib
import json
import mmap
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from deepga_cli.errors import NoiseTableError, NoiseTableMismatchError
from deepga_cli.genome.atomic import write_atomic

GENERATOR = "numpy.random.RandomState.randn:float32"
PAPER_SEED = 123
PAPER_LENGTH = 250_000_000
CHUNK = 10_000_000  # floats per build chunk: 80 MB of float64 at a time keeps the peak ~0.2 GB
PROBES = 64  # blocks hashed at open time to catch an altered or swapped file cheaply
PROBE_BYTES = 4096

Progress = Callable[[int, int], None]  # (done, total) in floats


@dataclass(frozen=True)
class NoiseSpec:
    """Which table: generator, seed and length (in float32 values)."""

    generator: str = GENERATOR
    seed: int = PAPER_SEED
    length: int = PAPER_LENGTH

    def __post_init__(self):
        if self.generator != GENERATOR:
            raise NoiseTableError(
                f"noise generator {self.generator!r} is not supported; deepga builds only {GENERATOR!r}"
            )
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**32):
            raise NoiseTableError(f"noise seed must be an int in [0, 2^32), got {self.seed!r}")
        if not (isinstance(self.length, int) and 1 <= self.length <= 2**32):
            raise NoiseTableError(f"noise length must be an int in [1, 2^32], got {self.length!r}")

    @property
    def filename(self) -> str:
        return f"randn-seed{self.seed}-n{self.length}.f32"


@dataclass(frozen=True)
class NoiseIdentity:
    """A table's full identity, as recorded in every genome file."""

    generator: str
    seed: int
    length: int
    sha256: str

    @property
    def spec(self) -> NoiseSpec:
        return NoiseSpec(self.generator, self.seed, self.length)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> NoiseIdentity:
        return cls(str(d["generator"]), int(d["seed"]), int(d["length"]), str(d["sha256"]))

    def short(self) -> str:
        return f"randn(seed={self.seed}, n={self.length:,}) sha256:{self.sha256[:12]}"


def default_cache_dir() -> Path:
    """``$DEEPGA_CACHE_DIR``, else ``$XDG_CACHE_HOME/deepga``, else ``~/.cache/deepga``."""
    if os.environ.get("DEEPGA_CACHE_DIR"):
        return Path(os.environ["DEEPGA_CACHE_DIR"])
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "deepga"


def generate(spec: NoiseSpec, start: int = 0, stop: int | None = None) -> np.ndarray:
    """Values ``[start, stop)`` of the table, computed directly (no cache); for tests and checks."""
    stop = spec.length if stop is None else stop
    rs = np.random.RandomState(spec.seed)
    out, pos = [], 0
    while pos < stop:
        n = min(CHUNK, stop - pos)
        chunk = rs.randn(n).astype(np.float32)
        lo, hi = max(start - pos, 0), n
        if lo < hi:
            out.append(chunk[lo:hi])
        pos += n
    return np.concatenate(out) if out else np.zeros(0, np.float32)


def _probe_offsets(nbytes: int) -> list[int]:
    if nbytes <= PROBES * PROBE_BYTES:
        return list(range(0, nbytes, PROBE_BYTES))
    step = (nbytes - PROBE_BYTES) // (PROBES - 1)
    return [i * step for i in range(PROBES)]


def _probe_hash(path: Path, nbytes: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for off in _probe_offsets(nbytes):
            f.seek(off)
            h.update(f.read(PROBE_BYTES))
    return h.hexdigest()


def build(spec: NoiseSpec, path: Path, progress: Progress | None = None) -> NoiseIdentity:
    """Write the table to `path` (and its ``.json``) atomically, hashing as it goes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rs = np.random.RandomState(spec.seed)
    h = hashlib.sha256()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            done = 0
            while done < spec.length:
                n = min(CHUNK, spec.length - done)
                data = rs.randn(n).astype("<f4").tobytes()
                h.update(data)
                f.write(data)
                done += n
                if progress:
                    progress(done, spec.length)
            f.flush()
            os.fsync(f.fileno())
        identity = NoiseIdentity(spec.generator, spec.seed, spec.length, h.hexdigest())
        meta = dict(identity.to_json(), probe_sha256=_probe_hash(Path(tmp), spec.length * 4))
        write_atomic(path.with_suffix(".json"), json.dumps(meta, indent=1).encode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return identity


def _map(path: Path, length: int) -> np.ndarray:
    """Map `path` read-only as a plain float32 array (faulted in up front where Linux allows)."""
    flags = mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0)
    with open(path, "rb") as f:
        mm = mmap.mmap(f.fileno(), length * 4, flags=flags, prot=mmap.PROT_READ)
    # A plain ndarray over the map: np.memmap's per-slice Python overhead is too slow for decode.
    return np.frombuffer(mm, dtype="<f4", count=length)


class NoiseTable:
    """A read-only float32 table and its identity; `data` is shared memory (mmap)."""

    def __init__(self, data: np.ndarray, identity: NoiseIdentity, path: Path | None = None):
        self.data = data
        self.identity = identity
        self.path = path

    def __len__(self) -> int:
        return self.identity.length

    def window(self, offset: int, n: int) -> np.ndarray:
        """``table[offset : offset + n]`` as a view."""
        return self.data[offset : offset + n]

    @classmethod
    def in_memory(cls, spec: NoiseSpec) -> NoiseTable:
        """Generate a (small) table in memory; same identity as the cached one."""
        data = generate(spec)
        data.flags.writeable = False
        sha = hashlib.sha256(data.astype("<f4").tobytes()).hexdigest()
        return cls(data, NoiseIdentity(spec.generator, spec.seed, spec.length, sha))

    @classmethod
    def open_file(cls, path: Path) -> NoiseTable:
        """Map a table file; its ``.json`` gives the identity. Checks size and probes."""
        path = Path(path)
        meta_path = path.with_suffix(".json")
        try:
            meta = json.loads(meta_path.read_text())
            identity = NoiseIdentity.from_json(meta)
            probe = str(meta["probe_sha256"])
        except FileNotFoundError:
            raise NoiseTableError(
                f"noise table {path}: its identity file {meta_path} is missing; rebuild it with `deepga noise build --force`"
            ) from None
        except (ValueError, KeyError, TypeError) as e:
            raise NoiseTableError(
                f"noise table {path}: identity file {meta_path} is unreadable ({e}); rebuild it with `deepga noise build --force`"
            ) from None
        expected = identity.length * 4
        try:
            actual = path.stat().st_size
        except FileNotFoundError:
            raise NoiseTableError(f"noise table {path} does not exist; build it with `deepga noise build`") from None
        if actual != expected:
            raise NoiseTableError(
                f"noise table {path} must be {expected:,} bytes ({identity.length:,} float32) but is {actual:,}"
                " (truncated or altered); rebuild it with `deepga noise build --force`"
            )
        if _probe_hash(path, expected) != probe:
            raise NoiseTableError(
                f"noise table {path} fails its probe hash (the file was altered); rebuild it with `deepga noise build --force`"
            )
        return cls(_map(path, identity.length), identity, path)

    @classmethod
    def open(
        cls, spec: NoiseSpec, cache_dir: Path | None = None, build_missing: bool = True, progress: Progress | None = None
    ) -> NoiseTable:
        """The cached table for `spec`, built first if missing and `build_missing`."""
        path = Path(cache_dir or default_cache_dir()) / "noise" / spec.filename
        if not path.exists():
            if not build_missing:
                raise NoiseTableError(f"noise table {path} is not built; build it with `deepga noise build`")
            build(spec, path, progress)
        table = cls.open_file(path)
        if table.identity.spec != spec:
            raise NoiseTableError(f"noise table {path} holds {table.identity.short()}, not {spec}; rebuild it")
        return table

    def verify(self) -> str:
        """Re-hash every byte; raise NoiseTableError unless it matches the identity."""
        h = hashlib.sha256()
        step = CHUNK
        for i in range(0, len(self), step):
            h.update(np.ascontiguousarray(self.data[i : i + step]).astype("<f4", copy=False).tobytes())
        got = h.hexdigest()
        if got != self.identity.sha256:
            where = self.path or "in-memory table"
            raise NoiseTableError(
                f"noise table {where}: SHA-256 is {got[:16]}... but its identity says {self.identity.sha256[:16]}...;"
                " rebuild it with `deepga noise build --force`"
            )
        return got

    def require(self, identity: NoiseIdentity, what: str = "genome") -> None:
        """Raise NoiseTableMismatchError unless this is the table `identity` names."""
        if identity != self.identity:
            raise NoiseTableMismatchError(
                f"{what} was made with noise table {identity.short()}, but the table given is"
                f" {self.identity.short()}; use the table the {what} names (deepga builds it when you pass no --noise-file)"
            )


def open_for(identity: NoiseIdentity, cache_dir: Path | None = None, noise_file: Path | None = None,
             progress: Progress | None = None) -> NoiseTable:
    """The table a genome names: from `noise_file` if given, else the cache (built if missing)."""
    if noise_file is not None:
        table = NoiseTable.open_file(noise_file)
    else:
        table = NoiseTable.open(identity.spec, cache_dir, progress=progress)
    table.require(identity)
    return table
