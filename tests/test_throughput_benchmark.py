"""benchmarks/throughput.py's pairing of (c) with the limits: what it compares, and what it leaves out of (c)'s time."""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("throughput", ROOT / "benchmarks" / "throughput.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_each_generation_from_the_second_is_paired_with_the_rounds_on_both_sides(bench):
    rates = [1.0, 10.0, 20.0]  # generation 1 (start-up) is never paired
    rounds = [{"d": 4.0}, {"d": 16.0}, {"d": 25.0}]  # after generations 1, 2, 3
    assert bench.paired(rates, rounds, "d") == pytest.approx([10 / 8, 20 / 20])
    assert bench.paired(rates, rounds[:2], "d") == pytest.approx([10 / 8])  # no round after generation 3 yet
    assert bench._median_of([1.25, 1.0, 1.1], "x") == "1.10x (generations 2..4: 1.25/1.00/1.10)"


def test_the_rounds_between_generations_are_in_no_generations_time(bench, monkeypatch):
    monkeypatch.setattr(bench.run_mod, "start", lambda *a, **k: "run")

    def train(run):
        for frames in (100, 200, 300):
            time.sleep(0.05)
            yield {"generation_frames": frames}

    monkeypatch.setattr(bench.run_mod, "train", train)
    calls = []
    args = SimpleNamespace(game="Pong", population=2, truncation=1, candidates=1, elite_episodes=1, generations=3,
                           seed=0, noise_length=1 << 20, workers=1, group=8, device="cpu", cache_dir=None)
    out = bench.end_to_end(args, between=lambda: (calls.append(1), time.sleep(0.3)))
    assert len(calls) == 3  # after every generation, the last one too
    assert all(s < 0.3 for s in out["gen_s"]), out["gen_s"]  # each ~0.05 s, printed to 0.1 s
    seconds = [f / r for f, r in zip(out["frames"], out["rates"])]
    assert out["frames"] == [100, 200, 300] and all(0.05 <= s < 0.3 for s in seconds), seconds
    assert out["steady"] == pytest.approx(500 / sum(seconds[1:]))
