"""The paper's result tables from run folders: final scores, medians, head-to-head counts, rank-sum tests.

Such et al. 2018, Sec. 4 and SI: a run's final score is its best elite's
mean over 200 test episodes; a game's score for an algorithm is the median
of its runs' final scores; "head-to-head" counts the games on which one
algorithm's median is higher than another's (SI Table "Head-to-head"); and
significance is a Wilcoxon rank-sum test on the per-run final scores
(scipy.stats.ranksums, two-sided).  Higher scores are better on every game.
Runs pool by configuration (`runs.group_runs`): a column is an algorithm, or
an algorithm at one set of options, or a --label.  A rank-sum test with fewer
than `MIN_TEST_RUNS` runs on a side is reported as not testable, without a
p-value: with 1 run against 1 the smallest two-sided p is 0.32 whatever the
scores, and with 3 against 3 it is 0.05 at best.
This module returns data; the CLI renders it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from deepga_cli.reporting.runs import FinalScore, RunData, final_score, game_name, group_sort_key

MIN_TEST_RUNS = 5  # runs per side below which a rank-sum p-value is not reported


@dataclass(frozen=True)
class RankSum:
    """A Wilcoxon rank-sum test between two algorithms' final scores on one game."""

    env_id: str
    algo_a: str
    algo_b: str
    n_a: int
    n_b: int
    statistic: float | None  # positive: algo_a's scores rank higher; None when not testable
    p_value: float | None  # two-sided; None when not testable

    @property
    def testable(self) -> bool:
        """Whether both sides have at least `MIN_TEST_RUNS` runs (else no p-value is given)."""
        return min(self.n_a, self.n_b) >= MIN_TEST_RUNS


@dataclass(frozen=True)
class Report:
    """Everything `deepga report` shows, as data."""

    scores: list  # FinalScore per run, ordered by game, group, seed
    games: list  # env ids in display order
    algos: list  # groups in display order: algorithms, or "algo (options)" / "label:NAME" (see runs.group_runs)
    medians: dict  # env id -> algo -> median final score (only where the algo has runs)
    counts: dict  # env id -> algo -> number of runs
    wins: dict  # (a, b) -> games where a's median is higher than b's
    compared: dict  # (a, b) -> games where both have runs
    ranksums: list = field(default_factory=list)  # RankSum per game and pair of groups
    labels: dict = field(default_factory=dict)  # group -> its display name ("GA", "GA (population=24)", a --label)

    def to_json(self) -> dict:
        """A JSON-ready dict (the shape `deepga report --json` prints)."""
        return {
            "runs": [{"folder": str(s.run.folder), "env": s.run.env_id, "game": s.run.game, "algo": s.run.algo,
                      "group": s.run.key, "label": s.run.label, "seed": s.run.seed, "score": s.score, "source": s.source, "episodes": s.episodes,
                      "detail": s.detail} for s in self.scores],
            "medians": {g: {a: {"median": m, "runs": self.counts[g][a]} for a, m in row.items()}
                        for g, row in self.medians.items()},
            "head_to_head": [{"algo": a, "other": b, "games_higher": self.wins[(a, b)],
                              "games_compared": self.compared[(a, b)]} for (a, b) in self.wins],
            "ranksums": [{"env": r.env_id, "algo_a": r.algo_a, "algo_b": r.algo_b, "n_a": r.n_a, "n_b": r.n_b,
                          "statistic": r.statistic, "p_value": r.p_value, "testable": r.testable}
                         for r in self.ranksums],
            "labels": dict(self.labels),
        }


def build_report(runs: list[RunData]) -> Report:
    """Final scores, medians, head-to-head counts and rank-sum tests of `runs`.

    Args:
        runs: loaded run folders (`runs.load_runs`), any mix of games and algorithms.
    Returns:
        a `Report`.

    Example:
        >>> r = build_report(load_runs(["runs/ga-1", "runs/ga-2", "runs/rs-1"]))
        >>> r.medians["ALE/Frostbite"]["ga"]
    """
    from scipy.stats import ranksums

    scores = sorted((final_score(r) for r in runs),
                    key=lambda s: (game_name(s.run.env_id), s.run.env_id, group_sort_key(s.run), s.run.seed,
                                   str(s.run.folder)))
    games = list(dict.fromkeys(s.run.env_id for s in scores))
    first = {}
    for s in scores:
        first.setdefault(s.run.key, s.run)
    algos = sorted(first, key=lambda k: group_sort_key(first[k]))
    labels = {k: first[k].label for k in algos}
    per: dict[str, dict[str, list[float]]] = {g: {} for g in games}
    for s in scores:
        per[s.run.env_id].setdefault(s.run.key, []).append(s.score)
    medians = {g: {a: float(np.median(row[a])) for a in algos if a in row} for g, row in per.items()}
    counts = {g: {a: len(v) for a, v in row.items()} for g, row in per.items()}
    wins, compared = {}, {}
    for a in algos:
        for b in algos:
            if a == b:
                continue
            both = [g for g in games if a in medians[g] and b in medians[g]]
            compared[(a, b)] = len(both)
            wins[(a, b)] = sum(medians[g][a] > medians[g][b] for g in both)
    tests = []
    for g in games:
        present = [a for a in algos if a in per[g]]
        for i, a in enumerate(present):
            for b in present[i + 1:]:
                n_a, n_b = len(per[g][a]), len(per[g][b])
                if min(n_a, n_b) < MIN_TEST_RUNS:
                    tests.append(RankSum(g, a, b, n_a, n_b, None, None))
                    continue
                res = ranksums(per[g][a], per[g][b])
                tests.append(RankSum(g, a, b, n_a, n_b, float(res.statistic), float(res.pvalue)))
    return Report(scores, games, algos, medians, counts, wins, compared, tests, labels)


def head_to_head_matrix(report: Report) -> list[list]:
    """The paper's head-to-head table as rows: [row algo label, cell per column algo].

    A cell is the number of games on which the *column's* algorithm has the
    higher median than the *row's* (the paper's convention), None on the diagonal.
    """
    return [[report.labels.get(row, row)] + [None if row == col else report.wins[(col, row)] for col in report.algos]
            for row in report.algos]


def score_label(s: FinalScore) -> str:
    """The score-source column: 'eval.json (200 ep)', 'test.json (8 ep)' or 'log best_score'."""
    return f"{s.source} ({s.episodes} ep)" if s.episodes is not None else "log best_score"
