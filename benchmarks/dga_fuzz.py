"""A long run of the `.dga` schema fuzz: structured files with a recomputed checksum, so every schema check runs.

The test suite runs 600 cases of each generator (tests/test_dga_fuzz.py,
"schema fuzz"); this runs as many as asked, for the reader hardening of issue
20 (its probe ran 282,591 such files). Any exception other than a `DgaError`,
or a parsed file whose members or weights cannot be produced, fails the run.

    python benchmarks/dga_fuzz.py [--examples 20000]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=20_000, help="cases per generator (3 generators)")
    args = ap.parse_args(argv)
    env = dict(os.environ, DGA_FUZZ_EXAMPLES=str(args.examples), PYTHONPATH=str(ROOT))
    t = time.perf_counter()
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(ROOT / "tests" / "test_dga_fuzz.py"),
           "-k", "valid_checksum"]
    rc = subprocess.call(cmd, env=env, cwd=ROOT)
    seconds = time.perf_counter() - t
    print(f"{3 * args.examples:,} schema-fuzz cases in {seconds:.0f} s: {'all clean' if rc == 0 else 'FAILURES above'}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
