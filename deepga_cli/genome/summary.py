"""What `deepga info` reports about a .dga file, as JSON-ready data (also `deepga_cli.api.inspect`)."""

from __future__ import annotations

import hashlib
from pathlib import Path

from deepga_cli.genome import dga
from deepga_cli.genome.genome import sigma_runs


def genome_summary(path: Path, data: bytes, obj) -> dict:
    """The facts `info` reports, as JSON-ready data."""
    arch = obj.arch
    weights_bytes = arch.n_params * 4
    out = {
        "file": str(path),
        "file_bytes": len(data),
        "file_sha256": hashlib.sha256(data).hexdigest(),
        "format_version": dga.VERSION,
        "kind": "genome" if isinstance(obj, dga.GenomeFile) else "population",
        "noise": obj.noise.to_json(),
        "arch": arch.to_json(),
        "arch_name": arch.name,
        "n_params": arch.n_params,
        "tensors": {t.name: list(t.shape) for t in arch.tensors()},
        "env": obj.env,
        "meta": obj.meta,
        "obs_norm": obj.obs_mean is not None,
    }
    if isinstance(obj, dga.GenomeFile):
        g = obj.genome
        out.update(
            genome_sha256=g.digest(),
            init_offset=g.init,
            n_mutations=len(g),
            derived=g.children is not None,
            child_index_max=max(g.children, default=None) if g.children is not None else None,
            sigmas=[[c, s] for c, s in sigma_runs(g.sigmas)],
            compression_ratio=weights_bytes / len(data),
        )
    else:
        out.update(
            n_members=len(obj.genomes),
            n_mutations_max=max(_lengths(obj.genomes), default=0),
            state_keys=sorted(obj.state),
            compression_ratio=weights_bytes * len(obj.genomes) / len(data),
        )
    return out


def _lengths(genomes) -> list[int]:
    """Each member's mutation count; a population read from a file knows them without building its genomes."""
    return genomes.lengths() if hasattr(genomes, "lengths") else [len(g) for g in genomes]
