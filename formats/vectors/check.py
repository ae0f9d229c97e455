"""Conformance runner for `.dga` v1 decoders (formats/dga.md, "Conformance").

    python formats/vectors/check.py DECODER...              # e.g. ./mydecoder, or: node decode.js
    python formats/vectors/check.py python -m deepga_cli.genome.conformance

Runs the decoder command over every golden file (vectors.json "files") and
every bad file (vectors.json "bad", in bad/), all paths as arguments of one
call, and reads one JSON object per line of its output, one per file in
order: ``{"params_sha256": [hex, ...]}`` (one per genome, a population's in
member order) or ``{"error": "<error name of formats/dga.md>"}``. With
``--per-file`` it calls the decoder once per file instead (the output is then
one line). Prints a pass/fail table and exits 0 only if every vector passes.
Needs nothing but Python 3.8+; the decoder needs the 2^23-value noise table
named in vectors.json ("noise").
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def expectations(doc: dict) -> list[tuple[str, Path, dict]]:
    """(name, path, expected output) of every vector: good files first, then bad ones."""
    out = []
    for name, rec in sorted(doc["files"].items()):
        hashes = [rec["params_sha256"]] if rec["kind"] == "genome" else rec["member_params_sha256"]
        out.append((name, HERE / name, {"params_sha256": hashes}))
    for name, rec in sorted(doc["bad"].items()):
        out.append((f"bad/{name}", HERE / "bad" / name, {"error": rec["error"]}))
    return out


def run(decoder: list[str], paths: list[Path], timeout: float) -> list[object]:
    """The decoder's parsed output lines for `paths` (a string where a line is not JSON)."""
    try:
        proc = subprocess.run(decoder + [str(p) for p in paths], capture_output=True, text=True, timeout=timeout,
                              check=False)
    except (OSError, subprocess.TimeoutExpired) as e:
        return [f"decoder failed: {e}"] * len(paths)
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    if proc.returncode != 0 or len(lines) != len(paths):
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return [f"exit {proc.returncode}, {len(lines)} lines for {len(paths)} files: {tail[:200]}"] * len(paths)
    out = []
    for line in lines:
        try:
            out.append(json.loads(line))
        except ValueError:
            out.append(f"not JSON: {line[:80]}")
    return out


def verdict(expected: dict, got: object) -> tuple[bool, str]:
    if not isinstance(got, dict):
        return False, str(got)
    if "error" in expected:
        return got.get("error") == expected["error"], got.get("error") or "decoded (no error)"
    if "error" in got:
        return False, f"error {got['error']}"
    ok = got.get("params_sha256") == expected["params_sha256"]
    return ok, "same params_sha256" if ok else f"params_sha256 {str(got.get('params_sha256'))[:40]}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-file", action="store_true", help="call the decoder once per file")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per decoder call")
    ap.add_argument("--failures-only", action="store_true", help="print only the rows that fail")
    ap.add_argument("decoder", nargs=argparse.REMAINDER, help="the decoder command and its arguments")
    args = ap.parse_args(argv)
    if not args.decoder:
        ap.error("give the decoder command")
    doc = json.loads((HERE / "vectors.json").read_text())
    cases = expectations(doc)
    records = {**doc["files"], **{f"bad/{n}": r for n, r in doc["bad"].items()}}
    altered = [name for name, path, _ in cases
               if not path.exists() or hashlib.sha256(path.read_bytes()).hexdigest() != records[name]["sha256"]]
    if altered:  # a damaged checkout would test the wrong thing
        print(f"vector files missing or not the ones vectors.json records: {', '.join(altered[:5])}", file=sys.stderr)
        return 2
    paths = [p for _, p, _ in cases]
    if args.per_file:
        got = [run(args.decoder, [p], args.timeout)[0] for p in paths]
    else:
        got = run(args.decoder, paths, args.timeout)
    width = max(len(name) for name, _, _ in cases)
    failed = 0
    for (name, _, expected), result in zip(cases, got):
        ok, said = verdict(expected, result)
        failed += not ok
        if ok and args.failures_only:
            continue
        want = expected.get("error", "params_sha256")
        print(f"{'PASS' if ok else 'FAIL'}  {name:<{width}}  expected {want:<26}  got {said}")
    print(f"{len(cases) - failed} of {len(cases)} vectors pass ({len(doc['files'])} good, {len(doc['bad'])} bad)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
