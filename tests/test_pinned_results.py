"""Results never change by accident: tiny runs of every family and algorithm against pinned outcomes.

The cases (tests/pinned_runs.py) cover the GA, random search and GA-NS; Atari
(both preprocessing profiles), the sensor and image Hard Mazes and MuJoCo
with input normalisation; plain and derived seeds and a sigma schedule.
Each run goes through the CLI (`train`, `decode`, `eval` of the genome and of
its HDF5 export), so any refactor of the engine, the evaluators, the
environments or the formats that alters a score, a frame count or a weight
fails here.  A pinned log field must keep its value; new fields may appear.
"""

from __future__ import annotations

import json

import pytest

import pinned_runs

PINNED = json.loads(pinned_runs.PINNED.read_text())


@pytest.mark.parametrize("name", sorted(pinned_runs.CASES))
def test_tiny_run_gives_its_pinned_result(name, tmp_path, noise_cache):
    got = pinned_runs.outcome(name, tmp_path, noise_cache)
    want = PINNED[name]
    assert len(got["log"]) == len(want["log"])
    for g, (mine, pinned) in enumerate(zip(got["log"], want["log"]), 1):
        assert {k: mine.get(k) for k in pinned} == pinned, f"generation {g}"
    for key in ("elite_params_sha256", "best_params_sha256", "eval_dga", "eval_h5"):
        assert got[key] == want[key], key


def test_every_case_is_pinned():
    assert sorted(PINNED) == sorted(pinned_runs.CASES)
