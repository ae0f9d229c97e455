"""The shared Gaussian noise table that every seed indexes (paper Sec. 3.1, SI 7.4).

The default is the paper's own table: ``numpy.random.RandomState(123).randn(
250_000_000)`` cast to float32 (1 GB).  A table of length L is the prefix of
length L of the same stream, so tests use a small one.  A table's identity is
(generator, seed, length) plus the SHA-256 of its little-endian float32 bytes;
genomes record it and are decoded only against the same table.

Tables are built once, in chunks, into a cache folder and memory-mapped
read-only, so that every worker process on a machine shares one copy in the
page cache.  Next to ``<name>.f32`` lies ``<name>.json``: the identity and an
xxh3-128 digest of every 1 MiB block, both computed as the table is written.

No value leaves a `NoiseTable` unverified: the first time a process touches a
block (through `window`, `windows` or `data`) it hashes the block and compares
it with its digest, so each process checks exactly what it reads, each block
once, and a damaged byte anywhere is refused (`NoiseTableDamagedError`) before
it can become a weight.  `verify` and `verify_file` re-hash the whole file
against the SHA-256 that genomes name.

Why xxh3 and not SHA-256 for the blocks: they guard against damage (a flipped
bit, a truncated or swapped file); anyone able to rewrite the table can
rewrite its ``.json`` too, so a cryptographic hash there would buy nothing but
cost: on the 2-core dev VM the paper's table took 6 s to SHA-256 (`deepga
noise verify`) and 0.3 s to check against its block digests
(benchmarks/noise_verify.py), a cost every process would pay.
"""

from __future__ import annotations

import hashlib
import json
import mmap
import os
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import xxhash

from deepga_cli.errors import NoiseTableDamagedError, NoiseTableError, NoiseTableMismatchError, NoiseTableTooLargeError
from deepga_cli.genome.atomic import write_atomic
from deepga_cli.genome.cpus import available_cpus
from deepga_cli.genome.noise_digests import BLOCK_BYTES, BLOCK_HASH, DIGEST_BYTES, BlockHasher, block_digests, probe_hash

GENERATOR = "numpy.random.RandomState.randn:float32"
PAPER_SEED = 123
PAPER_LENGTH = 250_000_000
CHUNK = 10_000_000  # floats per build chunk: 80 MB of float64 at a time keeps the peak ~0.2 GB
# Tables a genome names are built on first use up to this size (decimal GB): the paper's is 1 GB,
# while a header may name up to 2^32 values (16 GB).
DEFAULT_MAX_TABLE_GB = 2.0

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

    def short(self) -> str:
        return f"randn(seed={self.seed}, n={self.length:,})"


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


def cache_path(spec: NoiseSpec, cache_dir: Path | None = None) -> Path:
    """Where the cache keeps `spec`'s table."""
    return Path(cache_dir or default_cache_dir()) / "noise" / spec.filename


def noise_command(verb: str, spec: NoiseSpec, path: Path | None = None) -> str:
    """``deepga noise VERB`` for `spec`'s table, with ``--cache-dir`` when `path` lies in another cache."""
    cmd = f"deepga noise {verb} --seed {spec.seed} --length {spec.length}"
    if path is not None and Path(path).name == spec.filename and Path(path).parent.name == "noise":
        cache = Path(path).parent.parent
        if cache.resolve() != default_cache_dir().resolve():
            cmd += f" --cache-dir {cache}"
    return cmd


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


def _meta_bytes(identity: NoiseIdentity, probe_sha256: str, digests: bytes, block_bytes: int) -> bytes:
    hexes = [digests[i : i + DIGEST_BYTES].hex() for i in range(0, len(digests), DIGEST_BYTES)]
    meta = dict(identity.to_json(), probe_sha256=probe_sha256, block_hash=BLOCK_HASH, block_bytes=block_bytes,
                block_digests=hexes)
    return json.dumps(meta, indent=1).encode()


def build(spec: NoiseSpec, path: Path, progress: Progress | None = None, expect: NoiseIdentity | None = None,
          block_bytes: int | None = None, named_by: str = "the genome") -> NoiseIdentity:
    """Write the table to `path` (and its ``.json``) atomically, hashing as it goes.

    With `expect` (the identity a genome names) nothing is kept unless the
    built table has that SHA-256: NoiseTableMismatchError instead.
    `block_bytes`: the verified block size (default BLOCK_BYTES).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    block_bytes = block_bytes or BLOCK_BYTES
    rs = np.random.RandomState(spec.seed)
    h, blocks = hashlib.sha256(), BlockHasher(block_bytes)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            done = 0
            while done < spec.length:
                n = min(CHUNK, spec.length - done)
                data = rs.randn(n).astype("<f4").tobytes()
                h.update(data)
                blocks.update(data)
                f.write(data)
                done += n
                if progress:
                    progress(done, spec.length)
            f.flush()
            os.fsync(f.fileno())
        identity = NoiseIdentity(spec.generator, spec.seed, spec.length, h.hexdigest())
        if expect is not None and identity != expect:
            remedy = "pass that table with --noise-file" if named_by == "the genome" else "restore the files that name it"
            raise NoiseTableMismatchError(
                f"{named_by} names noise table {expect.short()}, but deepga's {spec.short()} has"
                f" sha256:{identity.sha256[:12]}: it was made with a table deepga cannot build, so none"
                f" was kept; {remedy}"
            )
        meta = _meta_bytes(identity, probe_hash(Path(tmp), spec.length * 4), blocks.digests(), block_bytes)
        write_atomic(path.with_suffix(".json"), meta)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return identity


def _read_meta(path: Path) -> tuple[dict, NoiseIdentity]:
    """A table file's ``.json`` and the identity in it; NoiseTableError if missing or unreadable."""
    meta_path = path.with_suffix(".json")
    try:
        meta = json.loads(meta_path.read_text())
        return meta, NoiseIdentity.from_json(meta)
    except FileNotFoundError:
        raise NoiseTableError(
            f"noise table {path}: its identity file {meta_path} is missing; rebuild it with `deepga noise build --force`"
        ) from None
    except (ValueError, KeyError, TypeError) as e:
        raise NoiseTableError(
            f"noise table {path}: identity file {meta_path} is unreadable ({e}); rebuild it with `deepga noise build --force`"
        ) from None


def _block_meta(meta: dict, identity: NoiseIdentity, path: Path) -> tuple[bytes, int]:
    """The digests and block size a ``.json`` records, checked for form; NoiseTableError if absent or malformed."""
    spec = identity.spec
    if "block_digests" not in meta:
        raise NoiseTableError(
            f"noise table {path} was built by an older deepga, without the block digests that every read is checked"
            f" against; add them with `{noise_command('verify', spec, path)}` (it re-hashes the table against its"
            f" SHA-256) or rebuild it with `{noise_command('build', spec, path)} --force`"
        )
    size = meta.get("block_bytes")
    hexes = meta["block_digests"]
    ok = meta.get("block_hash") == BLOCK_HASH and type(size) is int and size > 0 and size % 4 == 0
    ok = ok and isinstance(hexes, list) and len(hexes) == -(-identity.length * 4 // size)
    ok = ok and all(isinstance(x, str) and len(x) == 2 * DIGEST_BYTES for x in hexes)
    try:
        digests = bytes.fromhex("".join(hexes)) if ok else b""
    except ValueError:
        ok = False
    if not ok:
        raise NoiseTableError(
            f"noise table {path}: the block digests in {path.with_suffix('.json')} are malformed; rebuild it with"
            f" `{noise_command('build', spec, path)} --force`"
        )
    return digests, size


def _check_size(path: Path, identity: NoiseIdentity) -> None:
    expected = identity.length * 4
    try:
        actual = path.stat().st_size
    except FileNotFoundError:
        raise NoiseTableError(f"noise table {path} does not exist; build it with `deepga noise build`") from None
    if actual != expected:
        raise NoiseTableError(
            f"noise table {path} must be {expected:,} bytes ({identity.length:,} float32) but is {actual:,}"
            f" (truncated or altered); rebuild it with `{noise_command('build', identity.spec, path)} --force`"
        )


def _map(path: Path, length: int) -> np.ndarray:
    """Map `path` read-only as a plain float32 array (faulted in up front where Linux allows)."""
    flags = mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0)
    with open(path, "rb") as f:
        mm = mmap.mmap(f.fileno(), length * 4, flags=flags, prot=mmap.PROT_READ)
    # A plain ndarray over the map: np.memmap's per-slice Python overhead is too slow for decode.
    return np.frombuffer(mm, dtype="<f4", count=length)


class NoiseTable:
    """A read-only float32 table and its identity, every value verified before it is handed out.

    `window`, `windows` and `data` hash each block the first time this
    process touches it and compare it with the digest recorded at build time
    (NoiseTableDamagedError on a mismatch); afterwards they are plain views
    of shared memory (mmap).
    """

    def __init__(self, data: np.ndarray, identity: NoiseIdentity, path: Path | None = None,
                 digests: bytes | None = None, block_bytes: int = BLOCK_BYTES):
        """`digests`: what `data` must match, block by block; None for values this process made itself."""
        self._data, self.identity, self.path, self.block_bytes = data, identity, path, block_bytes
        self._block = block_bytes // 4  # floats per block
        n_blocks = -(-len(data) // self._block)
        made_here = digests is None
        self._digests = block_digests(data, block_bytes) if made_here else digests
        if len(self._digests) != n_blocks * DIGEST_BYTES:
            raise NoiseTableError(f"noise table {path}: {len(self._digests) // DIGEST_BYTES} block digests for"
                                  f" {n_blocks} blocks; rebuild it with `{noise_command('build', identity.spec, path)} --force`")
        self._ok = bytearray(b"\x01" * n_blocks if made_here else n_blocks)  # 1: verified in this process
        self._left = 0 if made_here else n_blocks
        self._lock = threading.Lock()

    def __reduce__(self):
        # Another process (a Ray actor reading the object store) verifies again what it touches.
        return (_received, (self._data, self.identity, self.path, self._digests, self.block_bytes))

    def __len__(self) -> int:
        return self.identity.length

    @property
    def blocks_verified(self) -> tuple[int, int]:
        """(blocks verified in this process, blocks in all)."""
        return len(self._ok) - self._left, len(self._ok)

    @property
    def data(self) -> np.ndarray:
        """The whole table, every block verified first (once per process)."""
        if self._left:
            self.verify_blocks()
        return self._data

    def window(self, offset: int, n: int) -> np.ndarray:
        """``table[offset : offset + n]`` as a read-only view of verified values."""
        if self._left and n > 0:
            lo, hi = self._blocks_of(offset, n)
            if self._ok.find(0, lo, hi) >= 0:
                self._check(range(lo, hi))
        return self._data[offset : offset + n]

    def windows(self, offsets: Iterable[int], n: int, threads: int = 1) -> list[np.ndarray]:
        """`window` of every offset; blocks not yet verified are hashed in `threads` threads."""
        offsets = list(offsets)
        if self._left and n > 0:
            todo: set[int] = set()
            for offset in offsets:
                lo, hi = self._blocks_of(offset, n)
                if self._ok.find(0, lo, hi) >= 0:
                    todo.update(range(lo, hi))
            self._check(sorted(todo), threads)
        return [self._data[o : o + n] for o in offsets]

    def verify_blocks(self, threads: int | None = None) -> int:
        """Verify every block not yet verified in this process (in `threads`, default all CPUs); returns how many."""
        todo = [b for b in range(len(self._ok)) if not self._ok[b]]
        self._check(todo, threads or available_cpus())
        return len(todo)

    def _blocks_of(self, offset: int, n: int) -> tuple[int, int]:
        count = len(self._ok)
        return min(max(offset, 0) // self._block, count), min(-(-(offset + n) // self._block), count)

    def _check(self, blocks: Iterable[int], threads: int = 1) -> None:
        todo = [b for b in blocks if not self._ok[b]]
        if not todo:
            return
        raw, size = self._data.view(np.uint8), self.block_bytes

        def good(b: int) -> bool:
            return xxhash.xxh3_128_digest(raw[b * size : (b + 1) * size]) == self._digests[b * DIGEST_BYTES : (b + 1) * DIGEST_BYTES]

        if threads > 1 and len(todo) > 1:  # xxhash releases the GIL on large buffers
            with ThreadPoolExecutor(min(threads, len(todo))) as pool:
                results = list(pool.map(good, todo))
        else:
            results = [good(b) for b in todo]
        with self._lock:
            for b, ok in zip(todo, results):
                if ok and not self._ok[b]:
                    self._ok[b] = 1
                    self._left -= 1
        bad = [b for b, ok in zip(todo, results) if not ok]
        if bad:
            raise NoiseTableDamagedError(self._damage_line(bad))

    def _damage_line(self, bad: list[int]) -> str:
        lo = bad[0] * self.block_bytes
        hi = min(lo + self.block_bytes, len(self._data) * 4)
        more = f", and {len(bad) - 1:,} more blocks" if len(bad) > 1 else ""
        where = self.path or "(in memory)"
        return (f"noise table {where}: bytes {lo:,} to {hi:,} (block {bad[0]:,} of {len(self._ok):,}{more}) do not"
                " match the digest recorded when the table was built: the file was altered or damaged; rebuild it"
                f" with `{noise_command('build', self.identity.spec, self.path)} --force`")

    @classmethod
    def in_memory(cls, spec: NoiseSpec) -> NoiseTable:
        """Generate a (small) table in memory; same identity as the cached one."""
        data = generate(spec).astype("<f4", copy=False)
        data.flags.writeable = False
        sha = hashlib.sha256(data.tobytes()).hexdigest()
        return cls(data, NoiseIdentity(spec.generator, spec.seed, spec.length, sha))

    @classmethod
    def open_file(cls, path: Path) -> NoiseTable:
        """Map a table file; its ``.json`` gives the identity and block digests. Checks the size; blocks on use."""
        path = Path(path)
        meta, identity = _read_meta(path)
        digests, block_bytes = _block_meta(meta, identity, path)
        _check_size(path, identity)
        return cls(_map(path, identity.length), identity, path, digests, block_bytes)

    @classmethod
    def open(
        cls, spec: NoiseSpec, cache_dir: Path | None = None, build_missing: bool = True, progress: Progress | None = None,
        max_table_gb: float | None = None, expect: NoiseIdentity | None = None, named_by: str = "the genome",
    ) -> NoiseTable:
        """The cached table for `spec`, built first if missing and `build_missing`.

        The build is refused past `max_table_gb` (None: any size), and with `expect` (the identity
        `named_by`, a genome or a run, names) the table is kept only if it is that one (`build`).
        """
        path = cache_path(spec, cache_dir)
        if not path.exists():
            if not build_missing:
                raise NoiseTableError(f"noise table {path} is not built; build it with `{noise_command('build', spec, path)}`")
            _check_build_size(spec, max_table_gb, path, named_by)
            build(spec, path, progress, expect=expect, named_by=named_by)
        table = cls.open_file(path)
        if table.identity.spec != spec:
            raise NoiseTableError(f"noise table {path} holds {table.identity.short()}, not {spec}; rebuild it")
        return table

    def verify(self) -> str:
        """Re-hash every byte against the identity's SHA-256 (then every block counts as verified)."""
        h = hashlib.sha256()
        for i in range(0, len(self), CHUNK):
            h.update(self._data[i : i + CHUNK].view(np.uint8))
        got = h.hexdigest()
        if got != self.identity.sha256:
            where = self.path or "(in memory)"
            raise NoiseTableDamagedError(
                f"noise table {where}: SHA-256 is {got[:16]}... but its identity says {self.identity.sha256[:16]}...;"
                f" rebuild it with `{noise_command('build', self.identity.spec, self.path)} --force`"
            )
        with self._lock:
            self._ok[:] = b"\x01" * len(self._ok)
            self._left = 0
        return got

    def require(self, identity: NoiseIdentity, what: str = "genome") -> None:
        """Raise NoiseTableMismatchError unless this is the table `identity` names."""
        if identity != self.identity:
            raise NoiseTableMismatchError(
                f"{what} was made with noise table {identity.short()}, but the table given is"
                f" {self.identity.short()}; use the table the {what} names (deepga builds it when you pass no --noise-file)"
            )


def _received(data, identity, path, digests, block_bytes) -> NoiseTable:
    return NoiseTable(data, identity, path, digests, block_bytes)


def verify_file(path: Path, progress: Progress | None = None) -> tuple[NoiseIdentity, bool]:
    """Re-hash a table file against its identity's SHA-256 and return (identity, whether digests were written).

    A table from an older deepga (no block digests), or one whose digests
    disagree with bytes that match the SHA-256, gets its digests (re)written.
    """
    path = Path(path)
    meta, identity = _read_meta(path)
    _check_size(path, identity)
    try:
        recorded = _block_meta(meta, identity, path)
    except NoiseTableError:
        recorded = None
    size = BLOCK_BYTES if recorded is None else recorded[1]
    h, blocks, done = hashlib.sha256(), BlockHasher(size), 0
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK * 4):
            h.update(chunk)
            blocks.update(chunk)
            done += len(chunk) // 4
            if progress:
                progress(done, identity.length)
    got = h.hexdigest()
    if got != identity.sha256:
        raise NoiseTableDamagedError(
            f"noise table {path}: SHA-256 is {got[:16]}... but its identity says {identity.sha256[:16]}...;"
            f" rebuild it with `{noise_command('build', identity.spec, path)} --force`"
        )
    digests = blocks.digests()
    if recorded == (digests, size):
        return identity, False
    probe = meta.get("probe_sha256") if isinstance(meta.get("probe_sha256"), str) else probe_hash(path, identity.length * 4)
    write_atomic(path.with_suffix(".json"), _meta_bytes(identity, probe, digests, size))
    return identity, True


def _check_build_size(spec: NoiseSpec, max_table_gb: float | None, path: Path, named_by: str) -> None:
    """Raise NoiseTableTooLargeError if `spec`'s table (to be built at `path`) exceeds `max_table_gb` (None: no limit)."""
    if max_table_gb is not None and spec.length * 4 > max_table_gb * 1e9:
        raise NoiseTableTooLargeError(
            f"{named_by} names noise table {spec.short()}, {spec.length * 4 / 1e9:.3g} GB, larger than"
            f" --max-table-gb {max_table_gb:g}, so deepga does not build it on its own; build it deliberately with"
            f" `{noise_command('build', spec, path)}` (or raise --max-table-gb)"
        )


def open_for(identity: NoiseIdentity, cache_dir: Path | None = None, noise_file: Path | None = None,
             progress: Progress | None = None, max_table_gb: float | None = DEFAULT_MAX_TABLE_GB,
             named_by: str = "the genome") -> NoiseTable:
    """The table a genome (or a run, `named_by`) names: from `noise_file` if given, else the cache.

    A missing cached table is built first if it is at most `max_table_gb`,
    and kept only if it is the table `identity` names.
    """
    if noise_file is not None:
        table = NoiseTable.open_file(noise_file)
    else:
        table = NoiseTable.open(identity.spec, cache_dir, progress=progress, max_table_gb=max_table_gb, expect=identity,
                                named_by=named_by)
    table.require(identity)
    return table
