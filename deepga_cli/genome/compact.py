"""The smallest lossless encoding of a genome, and the check that it is lossless (formats/dga.md, Compact form)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from deepga_cli.errors import DgaError
from deepga_cli.genome.decode import decode
from deepga_cli.genome.dga import GenomeFile, dumps_genome, expect_genome, loads
from deepga_cli.genome.export import params_sha256
from deepga_cli.genome.noise import NoiseTable


def compress(gf: GenomeFile, strip_meta: bool = False) -> bytes:
    """The smallest lossless encoding of `gf` (formats/dga.md, Compact form).

    Args:
        gf: the genome file to re-encode.
        strip_meta: drop the optional provenance (`meta`); decoding never needs it.

    Returns:
        The bytes of a genome file that reads back to the same genome, table,
        architecture, environment and observation statistics: seeds at the
        bit width of the largest one (derived genomes: child indices), the
        header deflated with the preset dictionary D1.
    """
    if strip_meta:
        gf = replace(gf, meta={})
    g = gf.genome
    largest = g.init if g.children is not None else g.max_offset()
    return dumps_genome(gf, seed_dtype=f"bits:{max(1, largest.bit_length())}", dictionary=True)


def check_lossless(original: GenomeFile, data: bytes, table: NoiseTable) -> str:
    """The params SHA-256 that `original` and the file `data` both decode to on `table`.

    Raises NoiseTableMismatchError unless `table` is the one `original` names,
    and DgaError if `data` reads back to anything else (a bug: please report it).
    """
    table.require(original.noise)
    back = expect_genome(loads(data))
    same = (back.genome == original.genome and back.noise == original.noise and back.arch == original.arch
            and back.env == original.env and _same_array(back.obs_mean, original.obs_mean)
            and _same_array(back.obs_std, original.obs_std))
    if same:
        before, after = (params_sha256(decode(f.genome, f.arch, table)) for f in (original, back))
    if not same or before != after:
        raise DgaError("the compressed file does not read back to the same genome and weights;"
                       " this is a bug in deepga, please report it (nothing was written)")
    return before


def _same_array(a, b) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))
