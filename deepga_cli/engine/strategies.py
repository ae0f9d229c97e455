"""Strategies as ask/tell: the simple GA and random search (paper SI Algorithm 1).

A generation has two phases, each one `ask` (episodes to play) and one `tell`
(their returns):

1. population: N offspring, each the mutation ``theta + sigma * eps`` of a
   parent drawn uniformly with replacement from the parents (GA), or a fresh
   initialisation (random search); fitness = mean return of its episodes;
2. elite selection: generation 1 re-evaluates the top C, later generations the
   top C-1 plus the previous elite, on E extra episodes each; the highest mean
   is the new elite (with E = 0 the best training fitness is).

The next parents are the elite plus the best T-1 others (SI Algorithm 1's
``P <- [Elite, P - {Elite}]`` then truncation to T), so the elite survives
unmodified as the N+1-th individual.  `Strategy` owns the generation counter,
elite and best-so-far; subclasses write only `offspring`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deepga_cli.engine.config import TrainConfig
from deepga_cli.engine.seeding import episode_seeds, stream
from deepga_cli.genome.genome import Genome


@dataclass(frozen=True)
class Task:
    """Play `genome` for one episode per reset seed."""

    genome: Genome
    seeds: tuple[int, ...]


@dataclass(frozen=True)
class Outcome:
    """What playing a task gave: one return and one game-frame count per episode."""

    returns: tuple[float, ...]
    frames: tuple[int, ...]
    behaviors: tuple[tuple[float, ...], ...] | None = None  # per episode, where the env defines one


class Strategy:
    """Ask/tell base: the generation loop, elite selection and state; see the module doc."""

    name = "base"

    def __init__(self, config: TrainConfig, n_params: int, table_length: int):
        self.config = config
        self.offset_limit = table_length - n_params  # offsets lie in [0, offset_limit]
        self.generation = 0  # completed generations
        self.parents: list[Genome] = []
        self.elite: Genome | None = None
        self.elite_score = float("-inf")
        self.best: Genome | None = None  # best elite so far (by its re-evaluation mean)
        self.best_score = float("-inf")
        self.best_generation = 0
        self._phase = "population"
        self._population: list[Genome] = []
        self._fitness: np.ndarray | None = None
        self._train_frames = 0
        self._candidates: list[Genome] = []

    # --- subclasses -----------------------------------------------------
    def offspring(self, generation: int) -> list[Genome]:
        raise NotImplementedError

    def fresh(self, generation: int, n: int) -> list[Genome]:
        """`n` fresh initialisations for `generation`."""
        offsets = stream(self.config.seed, "init", generation).integers(0, self.offset_limit + 1, size=n)
        return [Genome(int(o)) for o in offsets]

    # --- ask/tell -------------------------------------------------------
    def ask(self) -> list[Task]:
        """The episodes to play next (population, then elite candidates)."""
        g, c = self.generation + 1, self.config
        if self._phase == "population":
            self._population = self.offspring(g)
            return [Task(x, tuple(episode_seeds(c.seed, "train-episode", g, i, c.episodes)))
                    for i, x in enumerate(self._population)]
        return [Task(x, tuple(episode_seeds(c.seed, "elite-episode", g, i, c.elite_episodes)))
                for i, x in enumerate(self._candidates)]

    def tell(self, outcomes: list[Outcome]) -> dict | None:
        """Take the outcomes of the last `ask`; returns the generation's record when it ends."""
        frames = sum(sum(o.frames) for o in outcomes)
        if self._phase == "population":
            self._fitness = np.array([np.mean(o.returns) for o in outcomes], dtype=np.float64)
            self._train_frames = frames
            order = self._order()
            c = self.config
            if c.elite_episodes == 0:
                return self._finish(self._population[order[0]], float(self._fitness[order[0]]), [], frames)
            k = c.elite_candidates if self.elite is None else c.elite_candidates - 1
            self._candidates = [self._population[i] for i in order[:k]]
            if self.elite is not None:
                self._candidates.append(self.elite)
            self._phase = "elite"
            return None
        means = [float(np.mean(o.returns)) for o in outcomes]
        best = int(np.argmax(means))  # first of equal means: the better-ranked candidate
        return self._finish(self._candidates[best], means[best], means, self._train_frames + frames)

    def _order(self) -> np.ndarray:
        """Population indices by fitness, best first; ties keep population order."""
        return np.argsort(-self._fitness, kind="stable")

    def _finish(self, elite: Genome, score: float, candidate_means: list[float], frames: int) -> dict:
        g = self.generation + 1
        order = self._order()
        others = [self._population[i] for i in order if self._population[i] != elite]
        self.parents = [elite] + others[: self.config.truncation - 1]
        self.elite, self.elite_score = elite, score
        if score > self.best_score:
            self.best, self.best_score, self.best_generation = elite, score, g
        self.generation = g
        self._phase = "population"
        fit = self._fitness
        return {
            "generation": g,
            "generation_frames": int(frames),
            "train_best": float(fit.max()),
            "train_median": float(np.median(fit)),
            "train_mean": float(fit.mean()),
            "elite_score": score,
            "elite_sha256": elite.digest(),
            "elite_mutations": len(elite),
            "candidate_scores": candidate_means,
            "best_score": self.best_score,
            "best_generation": self.best_generation,
        }

    # --- checkpoint state ----------------------------------------------
    def state(self) -> tuple[list[Genome], dict]:
        """Genomes and JSON state to resume from a generation boundary."""
        genomes = list(self.parents)
        for x in (self.elite, self.best):
            if x is not None:
                genomes.append(x)
        state = {
            "strategy": self.name,
            "generation": self.generation,
            "n_parents": len(self.parents),
            "has_elite": self.elite is not None,
            "elite_score": self.elite_score if self.elite is not None else None,
            "best_score": self.best_score if self.best is not None else None,
            "best_generation": self.best_generation,
        }
        return genomes, state

    def restore(self, genomes: list[Genome], state: dict) -> None:
        """Inverse of `state`."""
        n = state["n_parents"]
        self.generation = state["generation"]
        self.parents = list(genomes[:n])
        rest = list(genomes[n:])
        if state["has_elite"]:
            self.elite, self.elite_score = rest[0], state["elite_score"]
            self.best, self.best_score = rest[1], state["best_score"]
            self.best_generation = state["best_generation"]
        self._phase = "population"


class GeneticAlgorithm(Strategy):
    """The paper's simple GA: truncation selection, Gaussian mutation, one elite."""

    name = "ga"

    def offspring(self, generation: int) -> list[Genome]:
        n = self.config.population
        if not self.parents:
            return self.fresh(generation, n)
        choice = stream(self.config.seed, "parents", generation).integers(0, len(self.parents), size=n)
        offsets = stream(self.config.seed, "mutation", generation).integers(0, self.offset_limit + 1, size=n)
        sigma = self.config.sigma_at(generation)
        return [self.parents[int(k)].child(int(o), sigma) for k, o in zip(choice, offsets)]


class RandomSearch(Strategy):
    """The paper's baseline: every generation N fresh initialisations; elites chosen as in the GA."""

    name = "rs"

    def offspring(self, generation: int) -> list[Genome]:
        return self.fresh(generation, self.config.population)


STRATEGIES = {"ga": GeneticAlgorithm, "rs": RandomSearch}
