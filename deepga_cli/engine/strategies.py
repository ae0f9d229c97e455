"""Strategies as ask/tell: the simple GA, random search and GA-NS (paper SI Algorithms 1 and 2).

A generation has two phases, each one `ask` (episodes to play) and one `tell`
(their returns):

1. population: N offspring, each the mutation ``theta + sigma * eps`` of a
   parent drawn uniformly with replacement from the parents (GA), or a fresh
   initialisation (random search); fitness = mean return of its episodes;
2. elite selection: generation 1 re-evaluates the top C, later generations the
   top C-1 plus the previous elite, on E extra episodes each; the highest mean
   is the new elite.  With E = 0 (no re-evaluation, the paper's Humanoid and
   maze set-ups) the previous elite is played again as the N+1-th individual
   of the population phase, and stays elite unless an offspring scores higher.

The next parents are the elite plus the best T-1 others (SI Algorithm 1's
``P <- [Elite, P - {Elite}]`` then truncation to T), so the elite survives
unmodified as the N+1-th individual.  `Strategy` owns the generation counter,
elite and best-so-far; subclasses write only `offspring` (and GA-NS its way
of scoring and selecting: novelty instead of reward, see `NoveltySearch`).

Seed modes: "plain" draws each mutation's table offset from the run's
"mutation" stream; "derived" (the SI's compact encoding) gives offspring i of
parent p the child index j = how many children p has had so far in the run,
and derives the offset from p's lineage and j (`Genome.derived_child`), so
a genome file stores a few bits per mutation instead of 28.  The per-parent
counters are part of the state, so a long-lived elite never repeats a child.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deepga_cli.engine.config import TrainConfig
from deepga_cli.engine.novelty import novelty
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
        self.elite_behavior: np.ndarray | None = None  # mean behaviour of the elite's episodes, if any
        self.best: Genome | None = None  # best elite so far (by its re-evaluation mean)
        self.best_score = float("-inf")
        self.best_generation = 0
        self._phase = "population"
        self._population: list[Genome] = []
        self._fitness: np.ndarray | None = None
        self._behaviors: np.ndarray | None = None  # (N, d) mean behaviour per offspring, where the env has one
        self._train_frames = 0
        self._candidates: list[Genome] = []
        self._child_counts: list[int] = []  # derived seed mode: children each parent has had so far
        self._next_counts: dict[Genome, int] = {}
        self._parent_index: list[int] = []  # population index of each parent (-1: not in this population)

    # --- subclasses -----------------------------------------------------
    def offspring(self, generation: int) -> list[Genome]:
        raise NotImplementedError

    def fresh(self, generation: int, n: int) -> list[Genome]:
        """`n` fresh initialisations for `generation`."""
        offsets = stream(self.config.seed, "init", generation).integers(0, self.offset_limit + 1, size=n)
        if self.config.seed_mode == "derived":
            return [Genome.derived_root(int(o)) for o in offsets]
        return [Genome(int(o)) for o in offsets]

    def mutants(self, generation: int, n: int) -> list[Genome]:
        """`n` children of parents drawn uniformly with replacement, each one Gaussian mutation away."""
        c = self.config
        choice = stream(c.seed, "parents", generation).integers(0, len(self.parents), size=n)
        sigma = c.sigma_at(generation)
        if c.seed_mode == "derived":
            counts = list(self._child_counts) or [0] * len(self.parents)
            out = []
            for k in choice:
                out.append(self.parents[k].derived_child(counts[k], sigma, self.offset_limit + 1))
                counts[k] += 1
            self._next_counts = {}
            for p, count in zip(self.parents, counts):
                self._next_counts[p] = max(count, self._next_counts.get(p, 0))
            return out
        offsets = stream(c.seed, "mutation", generation).integers(0, self.offset_limit + 1, size=n)
        return [self.parents[int(k)].child(int(o), sigma) for k, o in zip(choice, offsets)]

    def score(self) -> None:
        """Selection scores of the population (`self._fitness` is its reward); GA-NS replaces them."""

    def select(self, elite: Genome) -> list[Genome]:
        """The next parents: the elite plus the best T-1 others by fitness (SI Algorithm 1)."""
        order = self._order_by_reward()
        others = [int(i) for i in order if self._population[i] != elite][: self.config.truncation - 1]
        in_pop = [i for i, x in enumerate(self._population) if x == elite]
        self._parent_index = [in_pop[0] if in_pop else -1] + others
        return [elite] + [self._population[i] for i in others]

    # --- ask/tell -------------------------------------------------------
    def ask(self) -> list[Task]:
        """The episodes to play next (population, then elite candidates)."""
        g, c = self.generation + 1, self.config
        if self._phase == "population":
            self._population = self.offspring(g)
            players = list(self._population)
            if self._replays_elite():  # no re-evaluation: the elite is the N+1-th individual, played again
                players.append(self.elite)
            return [Task(x, tuple(episode_seeds(c.seed, "train-episode", g, i, c.episodes)))
                    for i, x in enumerate(players)]
        return [Task(x, tuple(episode_seeds(c.seed, "elite-episode", g, i, c.elite_episodes)))
                for i, x in enumerate(self._candidates)]

    def tell(self, outcomes: list[Outcome]) -> dict | None:
        """Take the outcomes of the last `ask`; returns the generation's record when it ends."""
        frames = sum(sum(o.frames) for o in outcomes)
        if self._phase == "population":
            replayed = outcomes[len(self._population):]
            outcomes = outcomes[: len(self._population)]
            self._fitness = np.array([np.mean(o.returns) for o in outcomes], dtype=np.float64)
            self._behaviors = _mean_behaviors(outcomes)
            self._train_frames = frames
            self.score()
            order = self._order_by_reward()
            c = self.config
            if c.elite_episodes == 0:
                i = int(order[0])
                bc = None if self._behaviors is None else self._behaviors[i]
                if replayed:  # the previous elite keeps its place unless an offspring beats it
                    (o,) = replayed
                    if float(np.mean(o.returns)) >= self._fitness[i]:
                        bcs = _mean_behaviors(replayed)
                        return self._finish(self.elite, float(np.mean(o.returns)), [], frames,
                                            None if bcs is None else bcs[0])
                return self._finish(self._population[i], float(self._fitness[i]), [], frames, bc)
            k = c.elite_candidates if self.elite is None else c.elite_candidates - 1
            self._candidates = [self._population[i] for i in order[:k]]
            if self.elite is not None:
                self._candidates.append(self.elite)
            self._phase = "elite"
            return None
        means = [float(np.mean(o.returns)) for o in outcomes]
        best = int(np.argmax(means))  # first of equal means: the better-ranked candidate
        bcs = _mean_behaviors(outcomes)
        return self._finish(self._candidates[best], means[best], means, self._train_frames + frames,
                            None if bcs is None else bcs[best])

    def episodes_in_generation(self) -> int:
        """Episodes the next generation plays, both phases (the population, its replayed elite, the candidates)."""
        c = self.config
        return c.population * c.episodes + (c.episodes if self._replays_elite() else 0) + c.elite_candidates * c.elite_episodes

    @property
    def phase(self) -> str:
        """The phase the next `ask` plays: "population" or "elite" (re-evaluation of the candidates)."""
        return self._phase

    def _replays_elite(self) -> bool:
        return self.config.elite_episodes == 0 and self.elite is not None

    def _order_by_reward(self) -> np.ndarray:
        """Population indices by reward, best first; ties keep population order."""
        return np.argsort(-self._fitness, kind="stable")


    def _finish(self, elite: Genome, score: float, candidate_means: list[float], frames: int, elite_bc) -> dict:
        g = self.generation + 1
        self.parents = self.select(elite)
        if self.config.seed_mode == "derived":
            self._child_counts = [self._next_counts.get(p, 0) for p in self.parents]
        self.elite, self.elite_score = elite, score
        self.elite_behavior = None if elite_bc is None else np.asarray(elite_bc, dtype=np.float64)
        if score > self.best_score:
            self.best, self.best_score, self.best_generation = elite, score, g
        self.generation = g
        self._phase = "population"
        fit = self._fitness
        record = {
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
        if self.elite_behavior is not None:
            record["elite_behavior"] = [float(v) for v in self.elite_behavior]
        return record

    def generation_data(self) -> dict | None:
        """The last generation's behaviours for plots (None where the env defines none)."""
        if self._behaviors is None:
            return None
        n = len(self._behaviors)
        return {
            "generation": np.int64(self.generation),
            "population": self._behaviors.astype(np.float32),
            "fitness": self._fitness.astype(np.float64),
            "novelty": np.full(n, np.nan),
            "parents": np.asarray(self._parent_index, dtype=np.int64),
            "elite": np.asarray(self.elite_behavior, dtype=np.float32),
            "archive": np.zeros((0, self._behaviors.shape[1]), dtype=np.float32),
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
        if self.config.seed_mode == "derived":
            state["child_counts"] = list(self._child_counts)
        if self.elite_behavior is not None:
            state["elite_behavior"] = [float(v) for v in self.elite_behavior]
        return genomes, state

    def arrays(self) -> dict[str, np.ndarray]:
        """Typed arrays the checkpoint keeps beside the JSON state (GA-NS: its archive)."""
        return {}

    def restore(self, genomes: list[Genome], state: dict, arrays: dict | None = None) -> None:
        """Inverse of `state` and `arrays`."""
        n = state["n_parents"]
        self.generation = state["generation"]
        self.parents = list(genomes[:n])
        rest = list(genomes[n:])
        if state["has_elite"]:
            self.elite, self.elite_score = rest[0], state["elite_score"]
            self.best, self.best_score = rest[1], state["best_score"]
            self.best_generation = state["best_generation"]
        self._child_counts = list(state.get("child_counts", []))
        bc = state.get("elite_behavior")
        self.elite_behavior = None if bc is None else np.asarray(bc, dtype=np.float64)
        self._phase = "population"


def _mean_behaviors(outcomes: list[Outcome]) -> np.ndarray | None:
    """(n, d) mean behaviour of each outcome's episodes, or None when the env gives none."""
    if not outcomes or outcomes[0].behaviors is None:
        return None
    return np.array([np.mean(np.asarray(o.behaviors, dtype=np.float64), axis=0) for o in outcomes])


class GeneticAlgorithm(Strategy):
    """The paper's simple GA: truncation selection, Gaussian mutation, one elite."""

    name = "ga"

    def offspring(self, generation: int) -> list[Genome]:
        if not self.parents:
            return self.fresh(generation, self.config.population)
        return self.mutants(generation, self.config.population)


class RandomSearch(Strategy):
    """The paper's baseline: every generation N fresh initialisations; elites chosen as in the GA."""

    name = "rs"

    def offspring(self, generation: int) -> list[Genome]:
        return self.fresh(generation, self.config.population)


class NoveltySearch(GeneticAlgorithm):
    """GA-NS (SI Algorithm 2): the GA with novelty in place of reward for selection.

    Each generation's N offspring are scored, together with the previous
    generation's most novel individual carried over unmodified (with its
    behaviour: Algorithm 2's ``P_1``), by their novelty against each other
    and the archive (`novelty.novelty`, k = `config.novelty_k`); the T most
    novel are the next parents, the most novel first (it is the next carried
    individual). Then each offspring's behaviour enters the archive with
    probability `config.archive_p` (drawn from the "archive" stream; all
    novelties of a generation are computed before the archive grows).  The
    elite, for reporting only, is the highest-reward offspring (re-evaluated
    as in the GA when `elite_episodes` > 0); selection never sees reward.
    """

    name = "ns"

    def __init__(self, config: TrainConfig, n_params: int, table_length: int):
        super().__init__(config, n_params, table_length)
        self.archive: np.ndarray | None = None  # (A, d) archived behaviours
        self.carried_behavior: np.ndarray | None = None  # behaviour of parents[0], the carried individual
        self._novelty: np.ndarray | None = None

    def score(self) -> None:
        if self._behaviors is None:
            from deepga_cli.errors import ConfigError

            raise ConfigError("--algo ns needs an environment whose episodes have a behaviour characteristic"
                              " (the Hard Maze's final position); use --algo ga for this env")
        b = self._behaviors
        if self.archive is None:
            self.archive = np.zeros((0, b.shape[1]))
        points = b if self.carried_behavior is None else np.concatenate([b, self.carried_behavior[None]])
        self._novelty = novelty(points, self.archive, self.config.novelty_k)
        add = stream(self.config.seed, "archive", self.generation + 1).random(len(b)) < self.config.archive_p
        self.archive = np.concatenate([self.archive, b[add]])

    def select(self, elite: Genome) -> list[Genome]:
        n = len(self._population)
        # Ties keep population order, the carried individual (index n) last.
        order = np.argsort(-self._novelty, kind="stable")[: self.config.truncation]
        parents, index = [], []
        for i in order:
            i = int(i)
            parents.append(self._population[i] if i < n else self.parents[0])
            index.append(i if i < n else -1)
        self._parent_index = index
        top = int(order[0])
        self.carried_behavior = self._behaviors[top] if top < n else self.carried_behavior
        return parents

    def _finish(self, elite, score, candidate_means, frames, elite_bc) -> dict:
        nov = self._novelty
        record = super()._finish(elite, score, candidate_means, frames, elite_bc)
        record["novelty_best"] = float(nov.max())
        record["novelty_median"] = float(np.median(nov[: len(self._population)]))
        record["archive_size"] = int(len(self.archive))
        return record

    def generation_data(self) -> dict | None:
        data = super().generation_data()
        data["novelty"] = self._novelty[: len(self._population)].astype(np.float64)
        data["archive"] = self.archive.astype(np.float32)
        return data

    def state(self) -> tuple[list[Genome], dict]:
        genomes, state = super().state()
        if self.carried_behavior is not None:
            state["carried_behavior"] = [float(v) for v in self.carried_behavior]
        return genomes, state

    def arrays(self) -> dict[str, np.ndarray]:
        return {} if self.archive is None else {"archive": self.archive}

    def restore(self, genomes: list[Genome], state: dict, arrays: dict | None = None) -> None:
        super().restore(genomes, state, arrays)
        bc = state.get("carried_behavior")
        self.carried_behavior = None if bc is None else np.asarray(bc, dtype=np.float64)
        archive = (arrays or {}).get("archive")
        self.archive = None if archive is None else np.asarray(archive, dtype=np.float64)


STRATEGIES = {"ga": GeneticAlgorithm, "rs": RandomSearch, "ns": NoveltySearch}
