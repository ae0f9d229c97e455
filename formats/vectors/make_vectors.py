"""Generate the golden `.dga` vectors of formats/dga.md and their checksums (vectors.json).

The files index a prefix noise table of 2^23 values (the first 8,388,608 of the
paper's table, 32 MB), so that tests can build it in a fraction of a second.
Everything here is a literal: running this twice, or on another machine, gives
the same bytes. The good files come from deepga's writer (`files`) or are
crafted byte by byte (`crafted.good`); the bad files in bad/, one per
MUST-reject rule, are crafted too (`crafted.bad`) and listed in vectors.json
"bad" with the error the spec names. The tests (tests/test_dga_format.py)
import this module and check that the writer still reproduces every file byte
for byte, that each good file still decodes to the recorded params_sha256 and
that each bad file raises its error; `check.py` runs any decoder over them.

    python formats/vectors/make_vectors.py            # (re)write the files and vectors.json
    python formats/vectors/make_vectors.py --check    # compare only; exit 1 on any difference

A change that alters these bytes or checksums is a new format version
(STYLE.md, "Golden files are the contract").
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
try:
    import deepga_cli  # noqa: F401
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(HERE.parents[1]))

import numpy as np  # noqa: E402

sys.path.insert(0, str(HERE))  # crafted.py beside this file, also when a test loads this one by path
import crafted  # noqa: E402

from deepga_cli.genome import compact, derived, dga  # noqa: E402
from deepga_cli.genome.arch import Architecture, Layer  # noqa: E402
from deepga_cli.genome.decode import decode  # noqa: E402
from deepga_cli.genome.export import params_sha256  # noqa: E402
from deepga_cli.genome.genome import Genome  # noqa: E402
from deepga_cli.genome.noise import NoiseIdentity, NoiseSpec, NoiseTable  # noqa: E402
from deepga_cli.policies.registry import atari_large, mlp  # noqa: E402

TABLE = NoiseSpec(length=1 << 23)  # prefix of the paper's table; seeds are bits:23
VECTORS_JSON = HERE / "vectors.json"
BAD = "bad"  # the folder of the bad files, one per MUST-reject rule (crafted.bad)

# Small nets where size does not matter; the paper's Atari net where it does.
MLP = mlp((8,), 4, output="argmax", hidden=(16,))  # 212 parameters: fc/w fc/b out/w out/b
MLP_NORMC = mlp((8,), 2, output="continuous", init="normc", hidden=(16, 16))  # 450: fc1, fc2, out
ATARI = atari_large(n_outputs=18)  # 4,052,658 parameters; offsets must be <= 2^23 - N = 4,335,950
MLP_MODULUS = derived.modulus(TABLE.length, MLP.n_params)  # 8,388,397: derived offsets of MLP lie below it
ATARI_MODULUS = derived.modulus(TABLE.length, ATARI.n_params)  # 4,335,951

# input 9x9x2 -> conv 3x3 stride 2 valid (4x4x3) -> conv 4x4 stride 3 same (2x2x2; pads 1 before, 2 after) -> dense 4
CONV_NORMC = Architecture(
    "tiny-conv", (9, 9, 2),
    (Layer("conv", 3, "relu", 3, 2, "valid"), Layer("conv", 2, "tanh", 4, 3, "same"), Layer("dense", 4, "linear")),
    output="argmax", init="normc", std_hidden=1.0, std_out=0.1,
)
IMAGE_DENSE = Architecture("tiny-image-mlp", (3, 4, 2), (Layer("dense", 5, "relu"), Layer("dense", 3, "linear")))

LUNAR = {"id": "LunarLander-v3", "profile": "deepga-v1"}
FROSTBITE = {"id": "ALE/Frostbite-v5", "profile": "deepga-v1"}
META = {"deepga": "0.1.0", "note": "golden vector of formats/dga.md"}  # literal, not __version__


def _derived(init: int, children, sigmas, modulus: int) -> Genome:
    g = Genome.derived_root(init)
    for j, s in zip(children, sigmas):
        g = g.derived_child(j, s, modulus)
    return g


def files(noise: NoiseIdentity) -> dict[str, tuple[object, dict]]:
    """Each golden file's name -> (GenomeFile or PopulationFile, writer options).

    The option ``compress`` (with ``strip_meta``) writes with `compact.compress`
    instead of `dga.dumps_genome`.
    """
    init = 4_194_301
    five = Genome(init, (17, 8_388_000, 1_234_567, 77_777, 3_000_001), (0.005, 0.005, 0.005, 0.002, 0.002))
    a, b = Genome(101).child(2_000_000, 0.005), Genome(202)
    population = (
        Genome(101),  # an unmutated root
        a,
        a.child(3_000_000, 0.005),
        a.child(3_000_000, 0.005).child(4_000_000, 0.002),  # shares two nodes with the previous member
        a.child(5_000_000, 0.002),
        b.child(6_000_000, 0.002),
        a,  # the elite, copied unchanged: a member may repeat a node
    )
    # A derived lineage: index 2,000 (a long-lived parent's child) makes the Rice code use its unary part.
    mlp_derived = _derived(4_194_301, (0, 3, 1, 2_000, 5, 17), (0.005,) * 3 + (0.002,) * 3, MLP_MODULUS)
    r = Genome.derived_root(101)
    d = r.derived_child(0, 0.005, MLP_MODULUS)
    derived_population = (
        r,  # a derived root
        d,
        d.derived_child(0, 0.005, MLP_MODULUS),
        d.derived_child(1, 0.002, MLP_MODULUS),  # a sibling: same parent, next child index
        d.child(5_000_000, 0.002),  # a plain mutation of a derived genome: a plain genome
        Genome(202).child(6_000_000, 0.002),  # a plain lineage beside the derived ones
        d,
    )
    return {
        "genome-mlp-init.dga": (dga.GenomeFile(Genome(init), noise, MLP, LUNAR, meta=META), {}),
        "genome-mlp-5mut.dga": (
            dga.GenomeFile(
                five, noise, MLP, LUNAR,
                obs_mean=np.array([0.0, 0.5, -0.25, 1.0, 0.125, -2.0, 0.0, 3.5]),
                obs_std=np.array([1.0, 2.0, 0.5, 0.25, 1.5, 4.0, 1e-3, 8.0]),
                meta=dict(META, run_id="golden", generation=5, fitness=123.5, created="2018-01-01T00:00:00Z"),
            ),
            {},
        ),
        "genome-mlp-normc-deflate.dga": (
            dga.GenomeFile(Genome(8_000_000, (1, 2, 3, 8_387_000), (0.01,) * 4), noise, MLP_NORMC,
                           {"id": "Pendulum-v1", "profile": "deepga-v1"}, meta=META),
            {"deflate": True, "seed_dtype": "<u4"},
        ),
        "genome-atari-large-3mut.dga": (
            dga.GenomeFile(Genome(0, (4_335_950, 1_000_000, 123_456), (0.002,) * 3), noise, ATARI, FROSTBITE, meta=META),
            {},
        ),
        "genome-mlp-derived.dga": (dga.GenomeFile(mlp_derived, noise, MLP, LUNAR, meta=META), {}),
        "genome-atari-large-compressed.dga": (
            # the largest seed, 3,000,000, needs 22 bits: one fewer than the table's 23
            dga.GenomeFile(Genome(2_000_001, (17, 3_000_000, 123_456), (0.002,) * 3), noise, ATARI, FROSTBITE, meta=META),
            {"compress": True},
        ),
        "genome-atari-large-derived-compressed.dga": (
            dga.GenomeFile(_derived(1_234_567, (0, 41, 7, 63, 2), (0.002,) * 5, ATARI_MODULUS), noise, ATARI, FROSTBITE,
                           meta=META),
            {"compress": True, "strip_meta": True},
        ),
        "population-mlp-derived.dga": (
            dga.PopulationFile(derived_population, noise, MLP, LUNAR, state={"generation": 2, "rng": "golden"},
                               meta=META),
            {},
        ),
        # --- the gaps of dga.md v1 that no file exercised (issue 21, point 14) ---
        "genome-conv-valid-normc.dga": (
            # `valid` and `same` convs, normc over conv windows, 28-bit seeds on a 23-bit table
            dga.GenomeFile(Genome(3_000_003, (5, 8_388_000), (0.01, 0.002)), noise, CONV_NORMC,
                           {"id": "Tiny-v0", "profile": "deepga-v1"}, meta=META),
            {"seed_dtype": "bits:28"},
        ),
        "genome-image-dense-bits32.dga": (
            # an image input with no conv layer (flattened in (H, W, C) order), 32-bit seeds
            dga.GenomeFile(Genome(7, (8_388_465, 1), (0.5, 0.001)), noise, IMAGE_DENSE,  # 2^23 - N: the last window
                           {"id": "Tiny-v0", "profile": "deepga-v1"}, meta=META),
            {"seed_dtype": "bits:32"},
        ),
        "genome-mlp-derived-u4.dga": (
            dga.GenomeFile(_derived(8_000_000, (0, 1, 2, 3), (0.01,) * 4, MLP_MODULUS), noise, MLP, LUNAR, meta=META),
            {"seed_dtype": "<u4"},
        ),
        "population-empty.dga": (dga.PopulationFile((), noise, MLP, LUNAR, state={"generation": 0}, meta=META), {}),
        "population-mlp.dga": (
            dga.PopulationFile(
                population, noise, MLP, LUNAR,
                state={"generation": 2, "rng": "golden"},
                arrays={"fitness": np.array([1.0, 2.5, -3.0, 4.25, 0.0, 9.5, 2.5])},
                meta=META,
            ),
            {},  # populations deflate their header by default
        ),
    }


def build_bytes(noise: NoiseIdentity) -> dict[str, bytes]:
    """The exact bytes of every good golden file: written by the current writer, or crafted (crafted.good)."""
    out = dict(crafted.good(noise))
    for name, (obj, kw) in files(noise).items():
        if kw.get("compress"):
            out[name] = compact.compress(obj, strip_meta=kw.get("strip_meta", False))
        elif isinstance(obj, dga.GenomeFile):
            out[name] = dga.dumps_genome(obj, **kw)
        else:
            out[name] = dga.dumps_population(obj, **kw)
    return out


def summary(data: bytes, table: NoiseTable) -> dict:
    """What vectors.json records for one file (decoding it against `table`)."""
    obj = dga.loads(data)
    out = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data), "n_params": obj.arch.n_params}
    if isinstance(obj, dga.GenomeFile):
        out.update(kind="genome", n_mutations=len(obj.genome),
                   params_sha256=params_sha256(decode(obj.genome, obj.arch, table)))
    else:
        out.update(kind="population", n_members=len(obj.genomes),
                   n_nodes=obj.genomes.n_nodes,
                   member_params_sha256=[params_sha256(decode(g, obj.arch, table)) for g in obj.genomes])
    return out


def vectors(table: NoiseTable) -> tuple[dict[str, bytes], dict]:
    """The golden files' bytes and the content of vectors.json."""
    blobs = build_bytes(table.identity)
    doc = {
        "noise": table.identity.to_json(),
        "files": {name: summary(data, table) for name, data in blobs.items()},
        "bad": {},
    }
    for name, error, rule, data in crafted.bad(table.identity):
        blobs[f"{BAD}/{name}"] = data
        doc["bad"][name] = {"error": error, "rule": rule, "sha256": hashlib.sha256(data).hexdigest()}
    return blobs, doc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the files on disk; write nothing")
    ap.add_argument("--cache-dir", type=Path, default=None, help="noise table cache (default: deepga's)")
    args = ap.parse_args(argv)
    table = NoiseTable.open(TABLE, cache_dir=args.cache_dir)
    blobs, doc = vectors(table)
    text = json.dumps(doc, indent=1, sort_keys=True) + "\n"
    if args.check:
        bad = [n for n, b in blobs.items() if not (HERE / n).exists() or (HERE / n).read_bytes() != b]
        if not VECTORS_JSON.exists() or VECTORS_JSON.read_text() != text:
            bad.append(VECTORS_JSON.name)
        for n in bad:
            print(f"differs: {n}", file=sys.stderr)
        return 1 if bad else 0
    (HERE / BAD).mkdir(exist_ok=True)
    for stale in set((HERE / BAD).glob("*.dga")) - {HERE / n for n in blobs}:
        stale.unlink()
    for name, data in blobs.items():
        (HERE / name).write_bytes(data)
    VECTORS_JSON.write_text(text)
    for name, s in doc["files"].items():
        print(f"{name}: {s['bytes']} bytes, sha256 {s['sha256'][:16]}...")
    print(f"{len(doc['bad'])} bad files in {BAD}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
