"""A training run's configuration: frozen, JSON round-trippable, paper defaults (SI Table 2).

`TrainConfig` decides the result: the same config gives the same run, byte
for byte.  `RunOptions` (workers, slots, device) only decide the speed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from deepga_cli.errors import ConfigError
from deepga_cli.genome.noise import PAPER_LENGTH, PAPER_SEED

ALGORITHMS = ("ga", "rs", "ns")
SEED_MODES = ("plain", "derived")


@dataclass(frozen=True)
class TrainConfig:
    """What a run computes. Defaults are the paper's Atari settings."""

    env: str = "Frostbite"  # environment short name or id (see `deepga envs`)
    algo: str = "ga"  # "ga": the simple GA; "rs": random search; "ns": the GA selecting by novelty (GA-NS)
    arch: str = "atari-large"  # network from the architecture registry
    init: str = "scaled"  # "scaled" (paper's Xavier variant) or "normc" (Humanoid experiments)
    population: int = 1000  # N offspring evaluated per generation; the unmodified elite is the +1
    truncation: int = 20  # T: parents are the elite plus the best T-1 others
    sigma: float = 0.002  # mutation power
    sigma_schedule: tuple = ()  # ((generation, sigma), ...): sigma from that generation on
    episodes: int = 1  # training episodes per individual; fitness is their mean
    elite_candidates: int = 10  # generation 1: the top C; later the top C-1 plus the previous elite
    elite_episodes: int = 30  # extra episodes per candidate (their frames count); 0 = no re-evaluation
    frames: int = 1_000_000_000  # budget in game frames (training + elite selection episodes)
    generations: int | None = None  # stop after this many generations as well, if set
    max_episode_frames: int = 20_000  # cap of a training or elite-selection episode, in game frames
    seed: int = 0  # the run seed: every random choice derives from it
    noise_seed: int = PAPER_SEED  # the noise table: RandomState(noise_seed).randn(noise_length)
    noise_length: int = PAPER_LENGTH
    profile: str | None = None  # the env's preprocessing profile; None: its family's default (Atari "deepga-v1")
    novelty_k: int = 25  # GA-NS: novelty = mean distance to this many nearest behaviours
    archive_p: float = 0.01  # GA-NS: chance that an offspring's behaviour enters the archive
    seed_mode: str = "plain"  # "plain": 28-bit table offsets; "derived": offsets hashed from parent + child index
    obs_norm_policies: int = 0  # inputs normalised by stats of this many random policies' episodes (0: none)

    def __post_init__(self):
        validate(self)

    def sigma_at(self, generation: int) -> float:
        """Mutation power used to make generation `generation`'s offspring."""
        s = self.sigma
        for g, value in sorted(self.sigma_schedule):
            if generation >= g:
                s = value
        return s

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["sigma_schedule"] = [list(x) for x in self.sigma_schedule]
        return d

    @classmethod
    def from_json(cls, d: dict) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"config has unknown keys {sorted(unknown)}; known keys are {sorted(known)}")
        d = dict(d)
        d["sigma_schedule"] = tuple((int(g), float(s)) for g, s in d.get("sigma_schedule", ()))
        return cls(**d)

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class RunOptions:
    """How fast a run goes; never what it computes."""

    workers: int = 0  # evaluation processes; 0 = one per CPU
    slots: int = 16  # episodes played at once per worker (vector env slots)
    device: str = "cpu"  # where forward passes run ("cpu" or "cuda")
    ray: str | None = None  # Ray cluster address ("auto" or HOST:PORT); None: this machine's processes
    group: int = 8  # at most this many episodes of one genome share a weight row and its forward (1: never)


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


def validate(c: TrainConfig) -> None:
    """Raise ConfigError naming the option, the rule, the value and the fix."""
    from deepga_cli.genome.arch import INIT_RULES

    _check(c.algo in ALGORITHMS, f"--algo must be one of {ALGORITHMS}, got {c.algo!r}")
    _check(c.seed_mode in SEED_MODES, f"--seed-mode must be one of {SEED_MODES}, got {c.seed_mode!r}")
    _check(isinstance(c.novelty_k, int) and c.novelty_k >= 1, f"--novelty-k must be >= 1, got {c.novelty_k}")
    _check(isinstance(c.archive_p, (int, float)) and 0 <= c.archive_p <= 1,
           f"--archive-p must be a probability in [0, 1], got {c.archive_p}")
    _check(isinstance(c.obs_norm_policies, int) and c.obs_norm_policies >= 0,
           f"--obs-norm-policies must be >= 0, got {c.obs_norm_policies}")
    _check(c.init in INIT_RULES, f"--init must be one of {INIT_RULES}, got {c.init!r}")
    _check(isinstance(c.population, int) and c.population >= 1, f"--population must be >= 1, got {c.population}")
    _check(
        isinstance(c.truncation, int) and 1 <= c.truncation <= c.population,
        f"--truncation must be between 1 and --population ({c.population}), got {c.truncation};"
        " lower --truncation or raise --population",
    )
    for name, s in [("--sigma", c.sigma)] + [(f"--sigma-schedule at generation {g}", s) for g, s in c.sigma_schedule]:
        _check(math.isfinite(s) and s > 0, f"{name} must be a finite number > 0, got {s}")
    for g, _ in c.sigma_schedule:
        _check(isinstance(g, int) and g >= 1, f"--sigma-schedule generations must be >= 1, got {g}")
    _check(isinstance(c.episodes, int) and c.episodes >= 1, f"--episodes must be >= 1, got {c.episodes}")
    _check(
        isinstance(c.elite_candidates, int) and 1 <= c.elite_candidates <= c.population,
        f"--elite-candidates must be between 1 and --population ({c.population}), got {c.elite_candidates}",
    )
    _check(isinstance(c.elite_episodes, int) and c.elite_episodes >= 0, f"--elite-episodes must be >= 0, got {c.elite_episodes}")
    _check(isinstance(c.frames, int) and c.frames > 0, f"--frames must be > 0 game frames, got {c.frames}")
    _check(c.generations is None or (isinstance(c.generations, int) and c.generations >= 1),
           f"--generations must be >= 1, got {c.generations}")
    _check(isinstance(c.max_episode_frames, int) and c.max_episode_frames >= 1,
           f"--max-episode-frames must be >= 1, got {c.max_episode_frames}")
    _check(isinstance(c.seed, int) and 0 <= c.seed < 2**63, f"--seed must be an int in [0, 2^63), got {c.seed}")
    _check(isinstance(c.noise_length, int) and 1 <= c.noise_length <= 2**32,
           f"--noise-length must be in [1, 2^32], got {c.noise_length}")
