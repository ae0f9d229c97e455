"""A generation's log record: one typed, frozen dataclass, one line of log.jsonl.

`train` yields one per generation; `to_json` is the line written to the log
(and kept in the checkpoint). Fields that only some runs have (GA-NS's
novelty, an env's behaviour) are None elsewhere and left out of the line, so
the log reads exactly as it did when records were dicts. ``record["key"]``
still works, for code written against those dicts.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class GenerationRecord:
    """What one generation did (scores are mean returns over each individual's episodes)."""

    generation: int  # 1-based
    generation_frames: int  # game frames of its training and elite-selection episodes
    train_best: float  # best fitness of the offspring
    train_median: float
    train_mean: float
    elite_score: float  # the elite's re-evaluation mean (its training fitness without re-evaluation)
    elite_sha256: str  # the elite genome's digest
    elite_mutations: int  # its length
    candidate_scores: list  # the re-evaluation mean of each elite candidate, in rank order
    best_score: float  # best elite so far
    best_generation: int  # the generation it was elite in
    elite_behavior: list | None = None  # the elite's mean behaviour, where the env defines one
    novelty_best: float | None = None  # GA-NS: the highest novelty of the generation
    novelty_median: float | None = None  # GA-NS: median novelty of the offspring
    archive_size: int | None = None  # GA-NS: behaviours in the archive after the generation
    frames: int | None = None  # game frames of the run so far (set by the run loop)
    wall_s: float | None = None  # seconds of the run so far (timing: differs between identical runs)
    fps: float | None = None  # this generation's game frames per second (timing)

    def to_json(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

    @classmethod
    def from_json(cls, d: dict) -> GenerationRecord:
        return cls(**d)

    def replace(self, **changes) -> GenerationRecord:
        return dataclasses.replace(self, **changes)

    def __getitem__(self, key: str):
        value = getattr(self, key, None) if key in _FIELDS else None
        if value is None:
            raise KeyError(key)
        return value

    def __contains__(self, key: str) -> bool:
        return key in _FIELDS and getattr(self, key) is not None

    def get(self, key: str, default=None):
        try:
            return self[key]
        except KeyError:
            return default


_FIELDS = frozenset(f.name for f in dataclasses.fields(GenerationRecord))
