"""A strategy's state as data: frozen dataclasses, and the one codec the checkpoint uses for all of them.

`State` is everything the next generation of the GA or random search
depends on; `NoveltyState` adds GA-NS's archive and carried behaviour (as
evosax keeps one state dataclass per strategy). A checkpoint stores a state
by walking its fields (`to_checkpoint`): genomes go to the population file's
genome list, numpy arrays to its typed arrays, everything else to JSON, so a
new field needs no new checkpoint code. `from_checkpoint` also reads the
hand-written layout of checkpoints from before deepga 0.2 (`n_parents`,
`has_elite`, ...), so their runs still resume.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from deepga_cli.genome.genome import Genome

INF = float("inf")


@dataclass(frozen=True)
class State:
    """The GA's (and random search's) state between generations."""

    generation: int = 0  # completed generations
    parents: tuple = ()  # the next generation's parents, the elite first (Genome)
    elite: Genome | None = None  # the last generation's elite
    elite_score: float = -INF  # its re-evaluation mean (its fitness without re-evaluation)
    elite_behavior: tuple | None = None  # mean behaviour of its episodes, where the env defines one
    best: Genome | None = None  # the best elite so far, by its score
    best_score: float = -INF
    best_generation: int = 0
    child_counts: tuple = ()  # derived seed mode: children each parent has had so far in the run

    def replace(self, **changes) -> State:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class NoveltyState(State):
    """GA-NS: the GA's state plus the novelty archive and the behaviour of the carried individual (parents[0])."""

    archive: np.ndarray | None = field(default=None, compare=False)  # (A, d) float64 archived behaviours
    carried_behavior: tuple | None = None


def to_checkpoint(state: State, name: str) -> tuple[list[Genome], dict, dict]:
    """(genomes, JSON document, arrays) holding `state` (of the strategy called `name`)."""
    genomes: list[Genome] = []
    arrays: dict[str, np.ndarray] = {}
    fields = {}
    for f in dataclasses.fields(state):
        v = getattr(state, f.name)
        if isinstance(v, Genome):
            fields[f.name] = {"genome": len(genomes)}
            genomes.append(v)
        elif isinstance(v, tuple) and v and all(isinstance(x, Genome) for x in v):
            fields[f.name] = {"genomes": [len(genomes), len(v)]}
            genomes.extend(v)
        elif isinstance(v, np.ndarray):
            fields[f.name] = {"array": f.name}
            arrays[f.name] = v
        elif isinstance(v, float) and not math.isfinite(v):
            fields[f.name] = {"float": repr(v)}  # JSON has no infinities
        else:
            fields[f.name] = list(v) if isinstance(v, tuple) else v
    return genomes, {"strategy": name, "generation": state.generation, "fields": fields}, arrays


def from_checkpoint(cls: type, genomes: list[Genome], doc: dict, arrays: dict) -> State:
    """Inverse of `to_checkpoint` (or the pre-0.2 layout) for the state class `cls`."""
    if "fields" not in doc:
        return _legacy(cls, genomes, doc, arrays)
    out = {}
    for f in dataclasses.fields(cls):
        if f.name not in doc["fields"]:
            continue  # a field added later: its default
        v = doc["fields"][f.name]
        if isinstance(v, dict) and "genome" in v:
            v = genomes[v["genome"]]
        elif isinstance(v, dict) and "genomes" in v:
            start, n = v["genomes"]
            v = tuple(genomes[start : start + n])
        elif isinstance(v, dict) and "array" in v:
            v = np.asarray(arrays[v["array"]], dtype=np.float64)
        elif isinstance(v, dict) and "float" in v:
            v = float(v["float"])
        elif isinstance(v, list):
            v = tuple(v)
        out[f.name] = v
    return cls(**out)


def _legacy(cls: type, genomes: list[Genome], doc: dict, arrays: dict) -> State:
    """A checkpoint state written by deepga 0.1's hand-written `state()`."""
    n = doc["n_parents"]
    rest = genomes[n:]
    has_elite = doc["has_elite"]
    out = dict(generation=doc["generation"], parents=tuple(genomes[:n]), best_generation=doc["best_generation"],
               child_counts=tuple(doc.get("child_counts", ())))
    if has_elite:
        out.update(elite=rest[0], elite_score=doc["elite_score"], best=rest[1], best_score=doc["best_score"])
    if doc.get("elite_behavior") is not None:
        out["elite_behavior"] = tuple(doc["elite_behavior"])
    if issubclass(cls, NoveltyState):
        if doc.get("carried_behavior") is not None:
            out["carried_behavior"] = tuple(doc["carried_behavior"])
        if arrays.get("archive") is not None:
            out["archive"] = np.asarray(arrays["archive"], dtype=np.float64)
    return cls(**out)
