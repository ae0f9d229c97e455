"""Tiny runs of every family and algorithm whose results are pinned (tests/test_pinned_results.py).

Each case is a `deepga train` command line; `outcome` runs it through the CLI
and returns what must never change by accident: the decoded weights'
params_sha256 of elite.dga and best.dga, every log.jsonl field but the timing
ones (a pinned field may not change; a new field may appear), and the scores of `deepga eval` on the elite (.dga and its HDF5
export).

A forward's last bits are the BLAS's: MKL runs other kernels on an Intel
AVX-512 CPU than on an AMD EPYC (its AVX2 path), so a maze or MuJoCo score
differs between them by ~1e-7 (docs/design.md, invariant 2: a run is
reproducible on the machine it ran on). So tests/data/pinned_results.json
holds one set of outcomes per kind of machine (`numerics`: the CPU's vendor,
torch's CPU kernels and torch's version).

    python tests/pinned_runs.py          # a change that must alter results (CHANGELOG says so): this
                                         # machine's set, the others dropped (they no longer hold)
    python tests/pinned_runs.py --add    # a kind of machine not pinned yet: its set beside the others
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

import h5py
import torch
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.genome.cpus import cpu_vendor

PINNED = Path(__file__).parent / "data" / "pinned_results.json"
# Log fields that measure wall-clock time, not the result.
TIMING_KEYS = ("fps", "wall_s")

COMMON = ["--generations", "3", "--noise-length", str(1 << 22), "--slots", "4", "--workers", "1",
          "--test-episodes", "1"]
CASES = {
    "atari-ga": ["--env", "Frostbite", "--arch", "nature-dqn", "--population", "6", "--truncation", "3",
                 "--sigma", "0.01", "--elite-candidates", "3", "--elite-episodes", "2",
                 "--max-episode-frames", "240", "--seed", "7"],
    "atari-rs-derived": ["--env", "Frostbite", "--arch", "nature-dqn", "--algo", "rs", "--population", "5",
                         "--truncation", "2", "--elite-candidates", "2", "--elite-episodes", "1",
                         "--max-episode-frames", "200", "--seed", "3", "--seed-mode", "derived"],
    "atari-paper2018": ["--env", "Frostbite", "--arch", "nature-dqn", "--preprocessing", "paper-2018",
                        "--population", "4", "--truncation", "2", "--elite-candidates", "2",
                        "--elite-episodes", "1", "--max-episode-frames", "160", "--seed", "5"],
    "maze-ns": ["--preset", "hard-maze", "--population", "12", "--truncation", "4", "--novelty-k", "3",
                "--archive-p", "0.5", "--seed", "2"],
    "maze-ga-derived": ["--preset", "hard-maze", "--algo", "ga", "--population", "10", "--truncation", "3",
                        "--seed", "4", "--seed-mode", "derived", "--sigma-schedule", "2:0.02"],
    "image-maze-ns": ["--preset", "image-hard-maze-small", "--population", "6", "--truncation", "2",
                      "--novelty-k", "2", "--max-episode-frames", "60", "--seed", "1"],
    "mujoco-ga-obsnorm": ["--env", "Hopper", "--arch", "mlp-small", "--init", "normc", "--population", "6",
                          "--truncation", "2", "--episodes", "2", "--elite-candidates", "2",
                          "--elite-episodes", "1", "--max-episode-frames", "50", "--obs-norm-policies", "4",
                          "--seed", "9"],
}


def numerics() -> str:
    """The kind of machine whose results a set of pins holds: CPU vendor, torch's CPU kernels, torch's version."""
    return f"{cpu_vendor()} {torch.backends.cpu.get_cpu_capability()} torch {torch.__version__}"


def invoke(args: list[str]) -> str:
    result = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert result.exit_code == 0, (args, result.output)
    return result.output


def outcome(name: str, work: Path, cache_dir: Path) -> dict:
    """Run case `name` in `work` and return its pinned facts."""
    run = work / name
    cache = ["--cache-dir", str(cache_dir)]
    invoke(["train", *CASES[name], *COMMON, *cache, "--quiet", "--out", str(run)])
    out = {"log": []}
    for line in (run / "log.jsonl").read_text().splitlines():
        rec = json.loads(line)
        out["log"].append({k: v for k, v in rec.items() if k not in TIMING_KEYS})
    for role in ("elite", "best"):
        h5 = work / f"{name}-{role}.h5"
        invoke(["decode", str(run / f"{role}.dga"), "-o", str(h5), "--quiet", *cache])
        with h5py.File(h5, "r") as f:
            out[f"{role}_params_sha256"] = str(f.attrs["params_sha256"])
    for source in (run / "elite.dga", work / f"{name}-elite.h5"):
        text = invoke(["eval", str(source), "--episodes", "2", "--seed", "11", "--workers", "1", "--json", *cache])
        summary = json.loads(text)
        out[f"eval_{source.suffix[1:]}"] = {"scores": summary["scores"], "frames": summary["frames"]}
    return out


def all_outcomes(cache_dir: Path) -> dict:
    with tempfile.TemporaryDirectory() as work:
        return {name: outcome(name, Path(work), cache_dir) for name in CASES}


if __name__ == "__main__":
    cache = Path(os.environ.get("DEEPGA_CACHE_DIR") or tempfile.mkdtemp())
    sets = json.loads(PINNED.read_text()) if "--add" in sys.argv[1:] else {}
    sets[numerics()] = all_outcomes(cache)
    PINNED.write_text(json.dumps(sets, indent=1, sort_keys=True) + "\n")
    print(f"wrote {PINNED}: results of {', '.join(sorted(sets))}", file=sys.stderr)
