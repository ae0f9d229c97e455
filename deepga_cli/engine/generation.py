"""One generation, played episode by episode: streaming results, progress, and a resumable partial state.

A generation is the strategy's phases (population, then elite
re-evaluation), each one `ask` and one `tell`. Every episode of a phase is
one work item keyed ``(phase, task, episode)``; its result is kept in the
generation's `Partial` as soon as the evaluator hands it back, so a
checkpoint taken at any moment holds every episode finished so far. Given the
strategy's state at the start of the generation, `ask` is a pure function of
it (every draw comes from a named stream of the run seed), so resuming replays
the asks, plays only the episodes missing from the partial state and tells the
same outcomes: the generation ends exactly as an uninterrupted one.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from deepga_cli.engine.evaluator import assemble, episodes_of

PHASES = ("population", "elite")  # a phase's index is the first part of its episodes' keys


@dataclass
class Partial:
    """The episodes finished so far in the generation being played: ``{(phase, task, episode): (return, frames, bc)}``."""

    generation: int  # the generation being played (1-based)
    results: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return sum(f for _, f, _ in self.results.values())

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The results as typed arrays for the checkpoint (returns as float64: exact)."""
        keys = sorted(self.results)
        out = {
            "partial_key": np.asarray(keys, dtype=np.int64).reshape(len(keys), 3),
            "partial_return": np.asarray([self.results[k][0] for k in keys], dtype=np.float64),
            "partial_frames": np.asarray([self.results[k][1] for k in keys], dtype=np.int64),
        }
        bcs = [self.results[k][2] for k in keys]
        if bcs and bcs[0] is not None:
            out["partial_behavior"] = np.asarray(bcs, dtype=np.float64)
        return out

    @classmethod
    def from_arrays(cls, generation: int, arrays: dict) -> Partial:
        keys = arrays.get("partial_key")
        if keys is None:
            return cls(generation)
        bcs = arrays.get("partial_behavior")
        results = {}
        for i, k in enumerate(np.asarray(keys).tolist()):
            bc = None if bcs is None else tuple(float(v) for v in bcs[i])
            results[tuple(k)] = (float(arrays["partial_return"][i]), int(arrays["partial_frames"][i]), bc)
        return cls(generation, results)


@dataclass(frozen=True)
class GenerationProgress:
    """Where the generation being played stands, after one more finished episode."""

    generation: int  # the generation being played (1-based)
    phase: str  # "population" or "elite" (re-evaluation of the elite candidates)
    episodes_done: int  # episodes of this generation finished, both phases
    episodes_total: int  # episodes this generation plays, both phases
    generation_frames: int  # game frames of this generation's finished episodes
    run_frames: int  # game frames of the whole run, this generation's finished episodes included


def play_generation(strategy, evaluator, partial: Partial, frames_before: int,
                    stop: threading.Event | None = None, on_episode=None):
    """Play (the rest of) one generation; its record, or None if `stop` was set before it ended.

    `on_episode(GenerationProgress)` is called after every finished episode.
    """
    total = strategy.episodes_in_generation()
    frames = partial.frames
    record = None
    while record is None:
        phase = PHASES.index(strategy.phase)
        tasks = strategy.ask()
        todo = [e for e in episodes_of(tasks, phase) if e.key not in partial.results]
        for key, ret, f, bc in evaluator.play(todo, strategy.parents, stop):
            partial.results[key] = (ret, f, bc)
            frames += f
            if on_episode is not None:
                on_episode(GenerationProgress(partial.generation, PHASES[phase], len(partial.results), total,
                                              frames, frames_before + frames))
        if stop is not None and stop.is_set() and any(e.key not in partial.results for e in todo):
            return None
        mine = {(t, e): v for (p, t, e), v in partial.results.items() if p == phase}
        record = strategy.tell(assemble(tasks, mine))
    return record
