"""Export decoded weights: HDF5 (one float32 dataset per named tensor) or .npz, and read HDF5 back.

Root attributes of the HDF5 file: ``dga_format_version``, ``genome_sha256``
(identity of the seeds), ``file_sha256`` (the .dga file's bytes), the noise
table identity and hash, ``architecture`` (JSON), ``env_id``,
``env_profile`` and ``params_sha256`` (SHA-256 of the concatenated
little-endian float32 parameters in layout order).

`read_h5` trusts nothing in the file it reads (docs/inputs.md).  It opens
no other file: no external link, soft link loop, virtual dataset, external
raw storage or filter (which may load a plugin library) is followed.  It
reads only the attributes it knows, each checked to be a scalar of the right
type first, and only datasets whose dtype, shape and storage the
architecture predicts, all checked before a byte of weights is read, so what
it allocates is bounded by the architecture and the file's size together.
The weights must then hash to ``params_sha256`` and be finite.  Every defect
is one WeightsFileError line: the file, the rule, the value, the fix.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deepga_cli.errors import (DeepgaError, WeightsChecksumError, WeightsFileError, WeightsLayoutError,
                               WeightsOutsideFileError)
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.atomic import write_atomic
from deepga_cli.genome.dga import VERSION, GenomeFile

FORMATS = ("h5", "npz")
H5_SIGNATURE = b"\x89HDF\r\n\x1a\n"  # the first 8 bytes of an HDF5 file without a user block (h5py writes none)
STRING_ATTRIBUTES = ("genome_sha256", "file_sha256", "noise_generator", "noise_sha256", "architecture", "env_id",
                     "env_profile", "params_sha256")
INT_ATTRIBUTES = ("dga_format_version", "noise_seed", "noise_length", "n_params")
REQUIRED_ATTRIBUTES = ("architecture", "env_id", "env_profile", "params_sha256")  # what playing the weights needs
MAX_STRING = 1 << 16  # characters in a string attribute; an architecture's JSON is under 1 KB
MAX_LINK_HOPS = 16  # soft links followed on one path before it counts as a loop


def params_sha256(theta: np.ndarray) -> str:
    """SHA-256 of the parameters as little-endian float32 bytes: the decoded-weight checksum."""
    return hashlib.sha256(np.ascontiguousarray(theta, dtype="<f4").tobytes()).hexdigest()


def tensors_of(arch: Architecture, theta: np.ndarray) -> dict[str, np.ndarray]:
    """Named views of the flat vector, in layout order and shapes."""
    return {t.name: theta[t.offset : t.offset + t.size].reshape(t.shape) for t in arch.tensors()}


def attributes(gf: GenomeFile, theta: np.ndarray, file_sha256: str) -> dict:
    """The metadata written next to the weights."""
    attrs = {
        "dga_format_version": VERSION,
        "genome_sha256": gf.genome.digest(),
        "file_sha256": file_sha256,
        "noise_generator": gf.noise.generator,
        "noise_seed": gf.noise.seed,
        "noise_length": gf.noise.length,
        "noise_sha256": gf.noise.sha256,
        "architecture": json.dumps(gf.arch.to_json(), sort_keys=True),
        "env_id": gf.env["id"],
        "env_profile": gf.env["profile"],
        "params_sha256": params_sha256(theta),
        "n_params": int(theta.size),
    }
    return attrs


def export(path, gf: GenomeFile, theta: np.ndarray, file_sha256: str, fmt: str = "h5") -> dict:
    """Write the decoded weights to `path` atomically; returns the attributes written."""
    attrs = attributes(gf, theta, file_sha256)
    tensors = tensors_of(gf.arch, theta)
    if gf.obs_mean is not None:
        tensors["obs_norm/mean"] = gf.obs_mean
        tensors["obs_norm/std"] = gf.obs_std
    buf = io.BytesIO()
    if fmt == "npz":
        arrays = {k.replace("/", "."): v for k, v in tensors.items()}
        arrays["__attributes__"] = np.frombuffer(json.dumps(attrs, sort_keys=True).encode(), dtype=np.uint8)
        np.savez(buf, **arrays)
    else:
        import h5py

        with h5py.File(buf, "w") as f:
            for name, a in tensors.items():
                f.create_dataset(name, data=a)
            f.attrs.update(attrs)
    write_atomic(Path(path), buf.getvalue())
    return attrs


@dataclass(frozen=True, eq=False)
class Weights:
    """An HDF5 export read back and checked: what `deepga eval` plays."""

    arch: Architecture
    theta: np.ndarray  # float32 (arch.n_params,), in layout order, hashing to attrs["params_sha256"]
    attrs: dict  # the known root attributes the file has: str or int
    obs_norm: tuple[np.ndarray, np.ndarray] | None  # float32 (mean, std) of vector observations, if recorded

    @property
    def env(self) -> dict:
        return {"id": self.attrs["env_id"], "profile": self.attrs["env_profile"]}


def read_h5(path) -> Weights:
    """Read an HDF5 file `deepga decode` wrote, trusting nothing in it.

    Raises:
        WeightsOutsideFileError: it would make the reader open another file.
        WeightsLayoutError: an attribute or dataset of the wrong kind, type,
            shape or storage for its architecture (or no architecture).
        WeightsChecksumError: the weights do not hash to params_sha256 or are not finite.
        WeightsFileError: not HDF5, or damaged past reading.
    """
    import h5py

    path = Path(path)
    fix = f"write it again with `deepga decode GENOME.dga -o {path.name}`"
    with open(path, "rb") as f:
        if f.read(len(H5_SIGNATURE)) != H5_SIGNATURE:
            raise WeightsFileError(f"{path}: not an HDF5 file (it does not start with the HDF5 signature); {fix}")
    size = path.stat().st_size
    try:
        with h5py.File(path, "r") as f:
            reader = _Reader(f, path, fix)
            attrs = reader.attributes()
            arch = reader.architecture(attrs["architecture"])
            if arch.n_params * 4 > size:
                raise WeightsLayoutError(f"{path}: its architecture has {arch.n_params:,} float32 parameters"
                                         f" ({arch.n_params * 4:,} bytes), more than the file's {size:,} bytes; {fix}")
            plan = [(t, reader.dataset(t.name, t.shape, "float32")) for t in arch.tensors()]
            norm = reader.obs_norm(arch)
            stored = sum(ds.id.get_storage_size() for _, ds in plan + (norm or []))
            if stored > size:
                raise WeightsLayoutError(f"{path}: its datasets claim {stored:,} bytes of storage, more than the"
                                         f" file's {size:,} bytes; {fix}")
            theta = np.empty(arch.n_params, dtype=np.float32)  # only now, bounded by the checks above
            for t, ds in plan:
                ds.read_direct(theta[t.offset : t.offset + t.size].reshape(t.shape))
            obs_norm = None
            if norm is not None:
                obs_norm = tuple(np.empty(ds.shape, dtype=np.float32) for _, ds in norm)
                for (_, ds), out in zip(norm, obs_norm):
                    ds.read_direct(out)
    except DeepgaError as e:
        if isinstance(e, WeightsFileError):
            raise
        raise WeightsLayoutError(f"{path}: not a deepga export: {e}; {fix}") from None  # a malformed architecture
    except (OSError, RuntimeError, KeyError, ValueError, TypeError) as e:  # h5py on a damaged file
        raise WeightsFileError(f"{path}: cannot read it as HDF5 ({type(e).__name__}: {_one_line(e)}): the file is"
                               f" damaged; {fix}") from None
    actual = params_sha256(theta)
    if actual != attrs["params_sha256"]:
        raise WeightsChecksumError(f"{path}: the weights do not match their checksum: params_sha256 attribute"
                                   f" {attrs['params_sha256'][:16]}..., weights hash to {actual[:16]}...;"
                                   " the file was altered or damaged: decode the genome again with `deepga decode`")
    for what, a in [("weights", theta)] + list(zip(("obs_norm/mean values", "obs_norm/std values"), obs_norm or ())):
        if not np.isfinite(a).all():
            raise WeightsChecksumError(f"{path}: {int((~np.isfinite(a)).sum()):,} of its {a.size:,} {what} are inf"
                                       f" or NaN; a deepga export has only finite ones; {fix}")
    if obs_norm is not None and not (obs_norm[1] > 0).all():
        raise WeightsLayoutError(f"{path}: obs_norm/std has {int((obs_norm[1] <= 0).sum()):,} value(s) <= 0, but it"
                                 f" divides the observations, so every std must be > 0; {fix}")
    return Weights(arch, theta, attrs, obs_norm)


def load_h5(path) -> tuple[Architecture, np.ndarray, dict]:
    """`read_h5` as (architecture, flat weights, attributes)."""
    w = read_h5(path)
    return w.arch, w.theta, w.attrs


def _one_line(e: Exception, limit: int = 200) -> str:
    text = " ".join(str(e).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


class _Reader:
    """The checks of `read_h5` on one open file; every method raises a WeightsFileError line."""

    def __init__(self, f, path: Path, fix: str):
        self.f, self.path, self.fix = f, path, fix

    def attributes(self) -> dict:
        """The known root attributes present, each a scalar of its type (others are never read)."""
        import h5py

        out = {}
        for name in STRING_ATTRIBUTES + INT_ATTRIBUTES:
            if name not in self.f.attrs:
                continue
            aid = self.f.attrs.get_id(name)
            is_string = name in STRING_ATTRIBUTES
            want = "a string" if is_string else "an integer"
            kind_ok = h5py.check_string_dtype(aid.dtype) is not None if is_string else aid.dtype.kind in "iu"
            if aid.shape != () or not kind_ok:
                kind = "string" if h5py.check_string_dtype(aid.dtype) is not None else aid.dtype
                got = f"of shape {aid.shape}" if aid.shape != () else f"of type {kind}"
                raise WeightsLayoutError(f"{self.path}: root attribute {name} must be {want}, but it is {got}; {self.fix}")
            if is_string and aid.dtype.itemsize > MAX_STRING:
                raise WeightsLayoutError(f"{self.path}: root attribute {name} holds {aid.dtype.itemsize:,} bytes, more"
                                         f" than the {MAX_STRING:,} a deepga export needs; {self.fix}")
            value = self.f.attrs[name]
            out[name] = self._string(name, value) if is_string else int(value)
        missing = [a for a in REQUIRED_ATTRIBUTES if a not in out]
        if missing:
            raise WeightsLayoutError(f"{self.path}: not a deepga export: root attribute(s) {', '.join(missing)}"
                                     f" missing; {self.fix}")
        return out

    def _string(self, name: str, value) -> str:
        try:
            text = bytes(value).decode("utf-8") if isinstance(value, (bytes, np.bytes_)) else str(value)
            text.encode("utf-8")  # a lone surrogate (undecodable bytes) cannot be printed or compared
        except UnicodeError:
            raise WeightsLayoutError(f"{self.path}: root attribute {name} is not valid UTF-8 text; {self.fix}") from None
        if len(text) > MAX_STRING:
            raise WeightsLayoutError(f"{self.path}: root attribute {name} holds {len(text):,} characters, more than"
                                     f" the {MAX_STRING:,} a deepga export needs; {self.fix}")
        return text

    def architecture(self, text: str) -> Architecture:
        try:
            desc = json.loads(text)
        except (ValueError, RecursionError) as e:
            raise WeightsLayoutError(f"{self.path}: not a deepga export: its architecture attribute is not JSON"
                                     f" ({_one_line(e, 80)}); {self.fix}") from None
        return Architecture.from_json(desc)

    def resolve(self, name: str):
        """The object at `name`, reached through hard links and in-file soft links only."""
        import h5py
        from h5py import h5l

        parts, node, hops = [p for p in name.split("/") if p not in ("", ".")], self.f, 0
        while parts:
            part = parts.pop(0)
            if not isinstance(node, h5py.Group):
                raise WeightsLayoutError(f"{self.path}: {name}: {node.name} is a dataset, not a group; {self.fix}")
            key = part.encode()
            if not node.id.links.exists(key):  # the link itself; nothing is followed
                raise WeightsLayoutError(f"{self.path}: not a deepga export: {name} is missing; {self.fix}")
            kind = node.id.links.get_info(key).type
            if kind == h5l.TYPE_SOFT:
                hops += 1
                if hops > MAX_LINK_HOPS:
                    raise WeightsOutsideFileError(f"{self.path}: {name}: its soft links loop (more than"
                                                  f" {MAX_LINK_HOPS} hops); {self.fix}")
                target = node.id.links.get_val(key).decode("utf-8", "replace")
                if target.startswith("/"):
                    node = self.f
                parts = [p for p in target.split("/") if p not in ("", ".")] + parts
            elif kind == h5l.TYPE_HARD:
                node = node[part]
            else:
                what = "an external link to another file" if kind == h5l.TYPE_EXTERNAL else "a user-defined link"
                raise WeightsOutsideFileError(f"{self.path}: {name} is {what}; deepga reads only the file it is"
                                              f" given; {self.fix}")
        return node

    def dataset(self, name: str, shape: tuple, want: str, itemsizes=(4,)):
        """The dataset at `name`, checked (not read): in this file, plain storage, all written, float of `shape`."""
        import h5py
        from h5py import h5d

        ds = self.resolve(name)
        if not isinstance(ds, h5py.Dataset):
            kind = "group" if isinstance(ds, h5py.Group) else type(ds).__name__
            raise WeightsLayoutError(f"{self.path}: {name} is a {kind}, not a dataset: a deepga export holds it as"
                                     f" a {want} dataset of shape {shape}; {self.fix}")
        dcpl = ds.id.get_create_plist()
        layout = dcpl.get_layout()
        if layout == h5d.VIRTUAL:
            raise WeightsOutsideFileError(f"{self.path}: dataset {name} is virtual (it maps other files); deepga"
                                          f" reads only the file it is given; {self.fix}")
        if dcpl.get_external_count():
            raise WeightsOutsideFileError(f"{self.path}: dataset {name} keeps its values in an external file;"
                                          f" deepga reads only the file it is given; {self.fix}")
        if dcpl.get_nfilters():
            filters = ", ".join(_one_line(dcpl.get_filter(i)[3].decode("utf-8", "replace") or "?", 40)
                                for i in range(dcpl.get_nfilters()))
            raise WeightsOutsideFileError(f"{self.path}: dataset {name} is stored through filter(s) {filters};"
                                          " deepga reads only plain datasets (a filter may load a plugin library);"
                                          f" {self.fix}")
        dt = ds.dtype
        if dt.kind != "f" or dt.itemsize not in itemsizes:
            raise WeightsLayoutError(f"{self.path}: dataset {name} holds {dt} values, not {want}; {self.fix}")
        if ds.shape != tuple(shape):
            raise WeightsLayoutError(f"{self.path}: dataset {name} has shape {ds.shape}, but the architecture says"
                                     f" {tuple(shape)}; {self.fix}")
        if layout == h5d.CHUNKED:
            expected = math.prod(-(-s // c) for s, c in zip(ds.shape, ds.chunks))
            written = ds.id.get_num_chunks()
            complete = written == expected
        else:
            written = ds.id.get_storage_size()
            expected = math.prod(shape) * dt.itemsize
            complete = written == expected
        if not complete:
            unit = "chunks" if layout == h5d.CHUNKED else "bytes"
            raise WeightsLayoutError(f"{self.path}: dataset {name} was never fully written ({written:,} of"
                                     f" {expected:,} {unit} stored); {self.fix}")
        return ds

    def obs_norm(self, arch: Architecture):
        """[(name, dataset)] of obs_norm/mean and obs_norm/std, checked, or None when the file has none."""
        if not self.f.id.links.exists(b"obs_norm"):
            return None
        if len(arch.input_shape) != 1:
            raise WeightsLayoutError(f"{self.path}: it records obs_norm, which normalises vector observations, but"
                                     f" its network takes images {tuple(arch.input_shape)}; {self.fix}")
        shape = tuple(arch.input_shape)
        return [(n, self.dataset(n, shape, "float64", itemsizes=(4, 8))) for n in ("obs_norm/mean", "obs_norm/std")]
