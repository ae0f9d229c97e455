"""Strategies on a synthetic task: GA-NS's novelty, archive and selection; exact state round trips."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from deepga_cli.engine.config import TrainConfig
from deepga_cli.engine.novelty import novelty
from deepga_cli.engine.state import from_checkpoint, to_checkpoint
from deepga_cli.engine.strategies import STRATEGIES, NoveltySearch, Outcome

N_PARAMS, TABLE = 1000, 1_000_000


def brute_novelty(points, archive, k):
    every = np.concatenate([points, archive]) if len(archive) else points
    out = []
    for i, p in enumerate(points):
        d = np.sum((every - p) ** 2, axis=1)
        d = np.delete(d, i)
        out.append(np.mean(np.sort(d)[:k]))
    return np.array(out)


@pytest.mark.parametrize("n,a,k", [(30, 0, 5), (40, 25, 25), (5, 3, 25), (50, 10, 1)])
def test_novelty_equals_brute_force(n, a, k):
    rng = np.random.default_rng(n + a + k)
    points = rng.uniform(0, 200, size=(n, 2))
    points[1] = points[-1]  # a duplicate behaviour counts at distance 0 for its twin
    archive = rng.uniform(0, 200, size=(a, 2))
    np.testing.assert_allclose(novelty(points, archive, k), brute_novelty(points, archive, k), rtol=1e-9)


def test_novelty_of_a_lone_point_is_zero():
    assert novelty(np.array([[1.0, 2.0]]), np.zeros((0, 2)), 25).tolist() == [0.0]


def behaviour(genome):
    """A deterministic fake behaviour: a point in [0, 200)^2 from the genome's seeds."""
    h = hashlib.sha256(repr((genome.init, genome.offsets)).encode()).digest()
    return (int.from_bytes(h[:4], "little") % 20000 / 100.0, int.from_bytes(h[4:8], "little") % 20000 / 100.0)


def play(tasks):
    out = []
    for t in tasks:
        x, y = behaviour(t.genome)
        out.append(Outcome(tuple(-float(np.hypot(x - 30, y - 20)) for _ in t.seeds), tuple(400 for _ in t.seeds),
                           tuple((x, y) for _ in t.seeds)))
    return out


def generation(strategy):
    record = None
    while record is None:
        record = strategy.tell(play(strategy.ask()))
    return record


def config(**kw):
    base = dict(env="HardMaze", algo="ns", arch="mlp", population=40, truncation=5, elite_candidates=3,
                elite_episodes=0, noise_length=TABLE, archive_p=0.1, novelty_k=5)
    base.update(kw)
    return TrainConfig(**base)


def test_ns_selects_the_most_novel_and_grows_the_archive():
    s = NoveltySearch(config(), N_PARAMS, TABLE)
    generation(s)
    data = s.generation_data()
    nov = data["novelty"]
    expect = brute_novelty(data["population"].astype(np.float64), np.zeros((0, 2)), 5)
    np.testing.assert_allclose(nov, expect, rtol=1e-5)
    top = np.argsort(-nov, kind="stable")[:5]
    assert data["parents"].tolist() == top.tolist()
    assert s.parents[0] == s._population[top[0]]
    # reward plays no part in selection, but the elite is the best-reward offspring
    assert s.elite == s._population[int(np.argmax(data["fitness"]))]
    sizes = []
    for _ in range(6):
        rec = generation(s)
        sizes.append(rec["archive_size"])
    assert sizes == sorted(sizes) and 0 < sizes[-1] < 7 * 40
    assert len(s.generation_data()["archive"]) == sizes[-1]


def test_ns_carries_its_most_novel_individual_with_its_behaviour():
    s = NoveltySearch(config(), N_PARAMS, TABLE)
    generation(s)
    carried, bc = s.parents[0], s.carried_behavior.copy()
    assert tuple(bc) == behaviour(carried)
    archive_before = s.archive.copy()
    generation(s)
    data = s.generation_data()
    # the N offspring were scored with the carried individual among their neighbours (archive as it was before)
    pts = np.concatenate([data["population"].astype(np.float64), bc[None]])
    expect = brute_novelty(pts, archive_before, 5)[:40]
    np.testing.assert_allclose(data["novelty"], expect, rtol=1e-5)


@pytest.mark.parametrize("algo", sorted(STRATEGIES))
def test_state_round_trip_resumes_exactly(algo):
    c = config(algo=algo, elite_episodes=2)
    a = STRATEGIES[algo](c, N_PARAMS, TABLE)
    for _ in range(3):
        generation(a)
    genomes, doc, arrays = to_checkpoint(a.state, a.name)
    doc = json.loads(json.dumps(doc))  # as a checkpoint's JSON header holds it
    b = STRATEGIES[algo](c, N_PARAMS, TABLE)
    b.restore(from_checkpoint(type(a.state), genomes, doc, arrays))
    assert b.state == a.state
    ra, rb = [generation(a) for _ in range(3)], [generation(b) for _ in range(3)]
    assert ra == rb
    assert a.parents == b.parents


def test_ga_elite_behaviour_comes_from_its_episodes():
    s = STRATEGIES["ga"](config(algo="ga", elite_episodes=2), N_PARAMS, TABLE)
    rec = generation(s)
    assert tuple(rec["elite_behavior"]) == pytest.approx(behaviour(s.elite))
    assert np.isnan(s.generation_data()["novelty"]).all()


@pytest.mark.parametrize("algo", ["ga", "ns"])
def test_without_re_evaluation_the_elite_is_replayed_and_never_lost(algo):
    s = STRATEGIES[algo](config(algo=algo, elite_episodes=0), N_PARAMS, TABLE)
    generation(s)
    tasks = s.ask()
    assert len(tasks) == 41 and tasks[-1].genome == s.elite  # the N+1-th individual
    s.tell(play(tasks))
    scores = [s.elite_score] + [generation(s)["elite_score"] for _ in range(8)]
    assert scores == sorted(scores)  # a deterministic task: the elite can only improve


@pytest.mark.parametrize("algo", ["ga", "ns"])
def test_derived_seed_mode_never_repeats_a_child_of_a_surviving_parent(algo):
    s = STRATEGIES[algo](config(algo=algo, seed_mode="derived", elite_episodes=0), N_PARAMS, TABLE)
    seen = set()
    for _ in range(5):
        generation(s)
        kids = [g for g in s._population if len(g)]
        for g in kids:
            assert g.children is not None and len(g.children) == len(g)
            assert (g.parent.digest(), g.children[-1]) not in seen
            seen.add((g.parent.digest(), g.children[-1]))
    assert len(s.state.child_counts) == len(s.parents)


@pytest.mark.parametrize("algo", sorted(STRATEGIES))
def test_a_checkpoint_state_of_deepga_0_1_still_resumes(algo):
    """The hand-written layout older checkpoints hold (parents, elite, best; n_parents, has_elite, ...)."""
    s = STRATEGIES[algo](config(algo=algo, seed_mode="derived", elite_episodes=0), N_PARAMS, TABLE)
    for _ in range(3):
        generation(s)
    st = s.state
    legacy = {"strategy": algo, "generation": st.generation, "n_parents": len(st.parents), "has_elite": True,
              "elite_score": st.elite_score, "best_score": st.best_score, "best_generation": st.best_generation,
              "child_counts": list(st.child_counts), "elite_behavior": list(st.elite_behavior)}
    arrays = {}
    if algo == "ns":
        legacy["carried_behavior"] = list(st.carried_behavior)
        arrays["archive"] = st.archive
    back = from_checkpoint(type(st), list(st.parents) + [st.elite, st.best], legacy, arrays)
    assert back == st
    if algo == "ns":
        np.testing.assert_array_equal(back.archive, st.archive)


def test_ga_ns_is_the_ga_with_another_selection_rule():
    ga, ns = STRATEGIES["ga"], STRATEGIES["ns"]
    assert issubclass(ns, ga)
    own = {k for k in vars(ns) if not k.startswith("__")}
    assert own == {"name", "selection"}  # no method of the GA is overridden
