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
elite and best-so-far, all in one frozen `state.State` that the checkpoint
stores as it is; subclasses write only `offspring`. How the next parents are
chosen is a rule the strategy holds: `RewardSelection` (the GA, random
search) or `NoveltySelection` (GA-NS: the GA scoring by novelty instead of
reward, SI Algorithm 2).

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
from deepga_cli.engine.records import GenerationRecord
from deepga_cli.engine.seeding import episode_seeds, stream
from deepga_cli.engine.state import NoveltyState, State
from deepga_cli.errors import ConfigError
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


class RewardSelection:
    """The GA's rule: the next parents are the elite plus the best T-1 others by reward (SI Algorithm 1)."""

    state_type = State

    def score(self, s: Strategy) -> None:
        """Selection scores of the population just told (reward needs none beyond the fitness)."""

    def select(self, s: Strategy, elite: Genome) -> tuple[list[Genome], list[int], dict]:
        """(next parents, their population indices (-1: not in this population), state changes)."""
        order = s.order_by_reward()
        others = [int(i) for i in order if s.population[i] != elite][: s.config.truncation - 1]
        in_pop = [i for i, x in enumerate(s.population) if x == elite]
        return [elite] + [s.population[i] for i in others], [in_pop[0] if in_pop else -1] + others, {}

    def record(self, s: Strategy) -> dict:
        """Extra fields of the generation's record."""
        return {}

    def data(self, s: Strategy, data: dict) -> dict:
        """The generation's behaviours for plots, completed by this rule."""
        return data


class NoveltySelection:
    """GA-NS's rule (SI Algorithm 2): the T most novel become the parents; reward plays no part.

    Each generation's N offspring are scored, together with the previous
    generation's most novel individual carried over unmodified (with its
    behaviour: Algorithm 2's ``P_1``), by their novelty against each other
    and the archive (`novelty.novelty`, k = `config.novelty_k`); the T most
    novel are the next parents, the most novel first (it is the next carried
    individual). Then each offspring's behaviour enters the archive with
    probability `config.archive_p` (drawn from the "archive" stream; all
    novelties of a generation are computed before the archive grows).  The
    elite, for reporting only, is the highest-reward offspring (re-evaluated
    as in the GA when `elite_episodes` > 0).
    """

    state_type = NoveltyState

    def score(self, s: Strategy) -> None:
        if s.behaviors is None:
            raise ConfigError("--algo ns needs an environment whose episodes have a behaviour characteristic"
                              " (the Hard Maze's final position); use --algo ga for this env")
        b, state = s.behaviors, s.state
        archive = np.zeros((0, b.shape[1])) if state.archive is None else state.archive
        carried = state.carried_behavior
        points = b if carried is None else np.concatenate([b, np.asarray(carried, dtype=np.float64)[None]])
        s.novelty = novelty(points, archive, s.config.novelty_k)
        add = stream(s.config.seed, "archive", state.generation + 1).random(len(b)) < s.config.archive_p
        s.next_archive = np.concatenate([archive, b[add]])

    def select(self, s: Strategy, elite: Genome) -> tuple[list[Genome], list[int], dict]:
        n = len(s.population)
        # Ties keep population order, the carried individual (index n) last.
        order = np.argsort(-s.novelty, kind="stable")[: s.config.truncation]
        parents, index = [], []
        for i in (int(i) for i in order):
            parents.append(s.population[i] if i < n else s.state.parents[0])
            index.append(i if i < n else -1)
        top = int(order[0])
        carried = tuple(float(v) for v in s.behaviors[top]) if top < n else s.state.carried_behavior
        return parents, index, {"archive": s.next_archive, "carried_behavior": carried}

    def record(self, s: Strategy) -> dict:
        nov = s.novelty
        return {"novelty_best": float(nov.max()), "novelty_median": float(np.median(nov[: len(s.population)])),
                "archive_size": int(len(s.state.archive))}

    def data(self, s: Strategy, data: dict) -> dict:
        data["novelty"] = s.novelty[: len(s.population)].astype(np.float64)
        data["archive"] = s.state.archive.astype(np.float32)
        return data


class Strategy:
    """Ask/tell base: the generation loop and elite selection over a frozen `State`; see the module doc.

    `state` is all a checkpoint needs; the rest (the population being played,
    its fitness, the elite candidates) lives only while a generation is played.
    """

    name = "base"
    selection = RewardSelection()

    def __init__(self, config: TrainConfig, n_params: int, table_length: int):
        self.config = config
        self.offset_limit = table_length - n_params  # offsets lie in [0, offset_limit]
        self.state: State = self.selection.state_type()
        # The generation being played:
        self._phase = "population"
        self.population: list[Genome] = []
        self.fitness: np.ndarray | None = None
        self.behaviors: np.ndarray | None = None  # (N, d) mean behaviour per offspring, where the env has one
        self.novelty: np.ndarray | None = None  # GA-NS: novelty of the offspring (and the carried individual)
        self.next_archive: np.ndarray | None = None  # GA-NS: the archive once this generation ends
        self._train_frames = 0
        self._candidates: list[Genome] = []
        self._next_counts: dict[Genome, int] = {}
        self._parent_index: list[int] = []  # population index of each parent (-1: not in this population)

    # --- the state, by name ---------------------------------------------
    generation = property(lambda self: self.state.generation)
    parents = property(lambda self: list(self.state.parents))
    elite = property(lambda self: self.state.elite)
    elite_score = property(lambda self: self.state.elite_score)
    best = property(lambda self: self.state.best)
    best_score = property(lambda self: self.state.best_score)
    best_generation = property(lambda self: self.state.best_generation)
    elite_behavior = property(lambda self: None if self.state.elite_behavior is None
                              else np.asarray(self.state.elite_behavior, dtype=np.float64))
    archive = property(lambda self: getattr(self.state, "archive", None))
    carried_behavior = property(lambda self: None if getattr(self.state, "carried_behavior", None) is None
                                else np.asarray(self.state.carried_behavior, dtype=np.float64))
    _population = property(lambda self: self.population)  # older name, kept for callers

    def restore(self, state: State) -> None:
        """Continue from `state` (a checkpoint's), at the start of its next generation."""
        self.state = state
        self._phase = "population"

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
        c, parents = self.config, self.state.parents
        choice = stream(c.seed, "parents", generation).integers(0, len(parents), size=n)
        sigma = c.sigma_at(generation)
        if c.seed_mode == "derived":
            counts = list(self.state.child_counts) or [0] * len(parents)
            out = []
            for k in choice:
                out.append(parents[k].derived_child(counts[k], sigma, self.offset_limit + 1))
                counts[k] += 1
            self._next_counts = {}
            for p, count in zip(parents, counts):
                self._next_counts[p] = max(count, self._next_counts.get(p, 0))
            return out
        offsets = stream(c.seed, "mutation", generation).integers(0, self.offset_limit + 1, size=n)
        return [parents[int(k)].child(int(o), sigma) for k, o in zip(choice, offsets)]

    # --- ask/tell -------------------------------------------------------
    def ask(self) -> list[Task]:
        """The episodes to play next (population, then elite candidates)."""
        g, c = self.generation + 1, self.config
        if self._phase == "population":
            self.population = self.offspring(g)
            players = list(self.population)
            if self._replays_elite():  # no re-evaluation: the elite is the N+1-th individual, played again
                players.append(self.elite)
            return [Task(x, tuple(episode_seeds(c.seed, "train-episode", g, i, c.episodes)))
                    for i, x in enumerate(players)]
        return [Task(x, tuple(episode_seeds(c.seed, "elite-episode", g, i, c.elite_episodes)))
                for i, x in enumerate(self._candidates)]

    def tell(self, outcomes: list[Outcome]) -> GenerationRecord | None:
        """Take the outcomes of the last `ask`; returns the generation's record when it ends."""
        frames = sum(sum(o.frames) for o in outcomes)
        if self._phase == "population":
            replayed = outcomes[len(self.population):]
            outcomes = outcomes[: len(self.population)]
            self.fitness = np.array([np.mean(o.returns) for o in outcomes], dtype=np.float64)
            self.behaviors = _mean_behaviors(outcomes)
            self._train_frames = frames
            self.selection.score(self)
            order = self.order_by_reward()
            c = self.config
            if c.elite_episodes == 0:
                i = int(order[0])
                bc = None if self.behaviors is None else self.behaviors[i]
                if replayed:  # the previous elite keeps its place unless an offspring beats it
                    (o,) = replayed
                    if float(np.mean(o.returns)) >= self.fitness[i]:
                        bcs = _mean_behaviors(replayed)
                        return self._finish(self.elite, float(np.mean(o.returns)), [], frames,
                                            None if bcs is None else bcs[0])
                return self._finish(self.population[i], float(self.fitness[i]), [], frames, bc)
            k = c.elite_candidates if self.elite is None else c.elite_candidates - 1
            self._candidates = [self.population[i] for i in order[:k]]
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

    def order_by_reward(self) -> np.ndarray:
        """Population indices by reward, best first; ties keep population order."""
        return np.argsort(-self.fitness, kind="stable")

    def _finish(self, elite: Genome, score: float, candidate_means: list[float], frames: int,
                elite_bc) -> GenerationRecord:
        g = self.generation + 1
        parents, self._parent_index, changes = self.selection.select(self, elite)
        if self.config.seed_mode == "derived":
            changes["child_counts"] = tuple(self._next_counts.get(p, 0) for p in parents)
        old = self.state
        new = old.replace(generation=g, parents=tuple(parents), elite=elite, elite_score=score,
                          elite_behavior=None if elite_bc is None else tuple(float(v) for v in elite_bc), **changes)
        if score > old.best_score:
            new = new.replace(best=elite, best_score=score, best_generation=g)
        self.state = new
        self._phase = "population"
        fit = self.fitness
        return GenerationRecord(
            generation=g,
            generation_frames=int(frames),
            train_best=float(fit.max()),
            train_median=float(np.median(fit)),
            train_mean=float(fit.mean()),
            elite_score=score,
            elite_sha256=elite.digest(),
            elite_mutations=len(elite),
            candidate_scores=candidate_means,
            best_score=new.best_score,
            best_generation=new.best_generation,
            elite_behavior=None if new.elite_behavior is None else list(new.elite_behavior),
            **self.selection.record(self),
        )

    def generation_data(self) -> dict | None:
        """The last generation's behaviours for plots (None where the env defines none)."""
        if self.behaviors is None:
            return None
        n = len(self.behaviors)
        data = {
            "generation": np.int64(self.generation),
            "population": self.behaviors.astype(np.float32),
            "fitness": self.fitness.astype(np.float64),
            "novelty": np.full(n, np.nan),
            "parents": np.asarray(self._parent_index, dtype=np.int64),
            "elite": np.asarray(self.state.elite_behavior, dtype=np.float32),
            "archive": np.zeros((0, self.behaviors.shape[1]), dtype=np.float32),
        }
        return self.selection.data(self, data)


def _mean_behaviors(outcomes: list[Outcome]) -> np.ndarray | None:
    """(n, d) mean behaviour of each outcome's episodes, or None when the env gives none."""
    if not outcomes or outcomes[0].behaviors is None:
        return None
    return np.array([np.mean(np.asarray(o.behaviors, dtype=np.float64), axis=0) for o in outcomes])


class GeneticAlgorithm(Strategy):
    """The paper's simple GA: truncation selection, Gaussian mutation, one elite."""

    name = "ga"

    def offspring(self, generation: int) -> list[Genome]:
        if not self.state.parents:
            return self.fresh(generation, self.config.population)
        return self.mutants(generation, self.config.population)


class RandomSearch(Strategy):
    """The paper's baseline: every generation N fresh initialisations; elites chosen as in the GA."""

    name = "rs"

    def offspring(self, generation: int) -> list[Genome]:
        return self.fresh(generation, self.config.population)


class NoveltySearch(GeneticAlgorithm):
    """GA-NS: the GA, selecting by novelty (`NoveltySelection`) instead of reward."""

    name = "ns"
    selection = NoveltySelection()


STRATEGIES = {"ga": GeneticAlgorithm, "rs": RandomSearch, "ns": NoveltySearch}
