"""deepga's decoder for the `.dga` conformance runner (``formats/vectors/check.py``).

    python -m deepga_cli.genome.conformance FILE...

prints one JSON line per FILE, in order: ``{"params_sha256": [hex, ...]}``
(one per genome: a genome file has one, a population one per member, in
member order) or ``{"error": "DgaBodyError"}``, the name of the error that
formats/dga.md assigns to the file's first defect. Noise tables come from
deepga's cache (``$DEEPGA_CACHE_DIR``), built on first use.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from deepga_cli.errors import DeepgaError
from deepga_cli.genome import dga
from deepga_cli.genome.decode import decode
from deepga_cli.genome.export import params_sha256
from deepga_cli.genome.noise import open_for


def result(path: Path, cache_dir: Path | None = None) -> dict:
    """What the runner expects for one file: its genomes' params_sha256, or the spec's error name."""
    try:
        obj = dga.read(path)
        genomes = [obj.genome] if isinstance(obj, dga.GenomeFile) else obj.genomes
        if not genomes:
            return {"params_sha256": []}
        table = open_for(obj.noise, cache_dir)
        # decode raises NonFiniteWeightsError itself (dga.md, Decoding: weights MUST be finite)
        return {"params_sha256": [params_sha256(decode(g, obj.arch, table)) for g in genomes]}
    except DeepgaError as e:
        return {"error": type(e).__name__}


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    for name in argv:
        print(json.dumps(result(Path(name))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
