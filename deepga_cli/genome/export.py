"""Export decoded weights: HDF5 (one float32 dataset per named tensor) or .npz.

Root attributes of the HDF5 file: ``dga_format_version``, ``genome_sha256``
(identity of the seeds), ``file_sha256`` (the .dga file's bytes), the noise
table identity and hash, ``architecture`` (JSON), ``env_id``,
``env_profile`` and ``params_sha256`` (SHA-256 of the concatenated
little-endian float32 parameters in layout order).
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import numpy as np

from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.atomic import write_atomic
from deepga_cli.genome.dga import VERSION, GenomeFile

FORMATS = ("h5", "npz")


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


def load_h5(path) -> tuple[Architecture, np.ndarray, dict]:
    """Read back an exported HDF5 file: architecture, flat weights (layout order), attributes."""
    import h5py

    with h5py.File(path, "r") as f:
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
        arch = Architecture.from_json(json.loads(attrs["architecture"]))
        theta = np.concatenate([np.asarray(f[t.name], dtype=np.float32).ravel() for t in arch.tensors()])
    return arch, theta, attrs
