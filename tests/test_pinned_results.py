"""Results never change by accident: tiny runs of every family and algorithm against pinned outcomes.

The cases (tests/pinned_runs.py) cover the GA, random search and GA-NS; Atari
(both preprocessing profiles), the sensor and image Hard Mazes and MuJoCo
with input normalisation; plain and derived seeds and a sigma schedule.
Each run goes through the CLI (`train`, `decode`, `eval` of the genome and of
its HDF5 export), so any refactor of the engine, the evaluators, the
environments or the formats that alters a score, a frame count or a weight
fails here.  A pinned log field must keep its value; new fields may appear.

On a kind of machine with pins of its own (`pinned_runs.numerics`) every value
must be equal. On another, the last bits of a score may differ (another BLAS
kernel): every count, hash, generation and genome must still be equal and
every float within 1e-5 relative of the first set's, and the test is then
reported skipped, naming the command that pins this machine's results.
"""

from __future__ import annotations

import json
import math

import pytest

import pinned_runs

SETS = json.loads(pinned_runs.PINNED.read_text())
RTOL = 1e-5  # an Intel Xeon's and an AMD EPYC's scores differed by 7e-7 at most (a GA-NS novelty)


def _near(got, want, where: str) -> None:
    """`got` equals `want` but for floats, which agree to RTOL."""
    if isinstance(want, dict) and isinstance(got, dict):
        assert got.keys() >= want.keys(), where
        for k in want:
            _near(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list) and isinstance(got, list):
        assert len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want)):
            _near(g, w, f"{where}[{i}]")
    elif isinstance(want, float) and isinstance(got, float):
        assert math.isclose(got, want, rel_tol=RTOL), (where, got, want)
    else:
        assert got == want, (where, got, want)


def _pinned_view(got: dict, want: dict) -> dict:
    """`got` as the pins hold it: the log records cut to their pinned fields (new fields may appear)."""
    log = [{k: mine.get(k) for k in pinned} for mine, pinned in zip(got["log"], want["log"])]
    return {**got, "log": log}


@pytest.mark.parametrize("name", sorted(pinned_runs.CASES))
def test_tiny_run_gives_its_pinned_result(name, tmp_path, noise_cache):
    got = pinned_runs.outcome(name, tmp_path, noise_cache)
    mine = pinned_runs.numerics()
    exact = mine in SETS
    want = SETS[mine if exact else min(SETS)][name]
    assert len(got["log"]) == len(want["log"])
    view = _pinned_view(got, want)
    if exact:
        for g, (got_g, want_g) in enumerate(zip(view["log"], want["log"]), 1):
            assert got_g == want_g, f"generation {g}"
        for key in ("elite_params_sha256", "best_params_sha256", "eval_dga", "eval_h5"):
            assert view[key] == want[key], key
        return
    _near({k: view[k] for k in want}, want, name)
    pytest.skip(f"no pins for this machine ({mine}): its results agree to {RTOL:g} with those of {min(SETS)}; "
                "`python tests/pinned_runs.py --add` pins them")


def test_every_case_is_pinned():
    assert SETS
    for results in SETS.values():
        assert sorted(results) == sorted(pinned_runs.CASES)


def test_another_machines_pins_allow_last_bits_only():
    """The comparison used where this machine has no pins: a float's last bits pass; a change does not."""
    want = SETS[min(SETS)]["maze-ns"]
    near = json.loads(json.dumps(want))
    near["log"][0]["elite_score"] *= 1 + 1e-7
    _near(near, want, "maze-ns")
    for path, value in ((("log", 0, "elite_score"), want["log"][0]["elite_score"] * (1 + 1e-4)),
                        (("log", 1, "frames"), want["log"][1]["frames"] + 1),
                        (("elite_params_sha256",), "0" * 64)):
        bad = json.loads(json.dumps(want))
        target = bad
        for step in path[:-1]:
            target = target[step]
        target[path[-1]] = value
        with pytest.raises(AssertionError):
            _near(bad, want, "maze-ns")
