"""The environments deepga knows, by name: one registry for the CLI, the tests and the docs.

Such et al. 2018 (Sec. 4.1) trained on 13 Atari games; every other game that
ale-py ships works the same way. An `EnvSpec` names one environment and its
preprocessing profile; `resolve_env` turns what a user typed into one, and
`env_info` / `make_slots` dispatch on its family.

A family is one entry in `FAMILIES`: its names, its profiles and the module
that builds its slots, which defines the same two functions,
``env_info(spec)`` and ``make_slots(spec, n_slots, max_frames, num_threads)``:

- ``"atari"``: the games ale-py ships ("Frostbite", "ALE/Frostbite"; a "-vN"
  suffix is accepted and selects nothing);
- ``"maze"``: the Hard Maze (``deepga/HardMaze-v0``, ``deepga/ImageHardMaze-v0``);
- ``"mujoco"``: Gymnasium's MuJoCo tasks by their Gymnasium ids, the version
  meaning what it means there ("Humanoid-v4" observes 376 numbers, "Humanoid"
  is the newest, v5, with 348), and any other registered Gymnasium id with
  continuous actions and vector observations. Its names come from
  Gymnasium's registry, read when first needed (importing gymnasium costs
  ~0.2 s, which `deepga --help` should not pay).
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import json
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import MappingProxyType

from deepga_cli.envs.atari import DEFAULT_PROFILE as ATARI_DEFAULT_PROFILE
from deepga_cli.envs.atari import PROFILES as ATARI_PROFILES
from deepga_cli.errors import UnknownNameError

# The paper's 13 games (Sec. 4.1): five where ES did well, four where it did
# badly, and the first four of the ALE set in alphabetical order.
PAPER_ATARI_GAMES = (
    "Amidar", "Assault", "Asterix", "Asteroids", "Atlantis", "Enduro", "Frostbite",
    "Gravitar", "Kangaroo", "Seaquest", "Skiing", "Venture", "Zaxxon",
)


def _rom_name(rom_id: str) -> str:
    """ale-py's short name of a ROM id: 'ms_pacman' -> 'MsPacman' (its `rom_id_to_name`)."""
    return rom_id.title().replace("_", "")


def _shipped_roms() -> list[str]:
    """The ROM ids ale-py ships, read from its md5.json without importing it (that import takes ~0.3 s)."""
    spec = importlib.util.find_spec("ale_py")
    if spec is None or not spec.submodule_search_locations:
        return []
    path = Path(list(spec.submodule_search_locations)[0]) / "roms" / "md5.json"
    try:
        return sorted(key.split(".")[0] for key in json.loads(path.read_text()))
    except (OSError, ValueError):
        return []


def _atari_games() -> Mapping[str, str]:
    """Short name -> ROM id for every shipped game; the paper's 13 even if ale-py is missing."""
    games = {_rom_name(rom): rom for rom in _shipped_roms()}
    for name in PAPER_ATARI_GAMES:  # all single words: the ROM id is the lower-case name
        games.setdefault(name, name.lower())
    return MappingProxyType(dict(sorted(games.items())))


ATARI_GAMES: Mapping[str, str] = _atari_games()  # short name ("Frostbite") -> ale-py ROM id ("frostbite")


@dataclass(frozen=True)
class EnvSpec:
    """One environment as deepga plays it: what it is and how its observations are made."""

    id: str  # canonical id, e.g. "ALE/Frostbite", "deepga/HardMaze-v0", "Humanoid-v5"; what files record
    family: str  # "atari", "maze" or "mujoco": the module that builds its slots
    game: str  # the family's own key: ale-py's ROM id for Atari ("frostbite"), the Gymnasium id for MuJoCo
    profile: str = ATARI_DEFAULT_PROFILE  # preprocessing profile name, e.g. "deepga-v1"

    @property
    def name(self) -> str:
        """The short name, e.g. "Frostbite", "HardMaze", "Humanoid-v5"."""
        name = self.id.split("/", 1)[-1]
        return _VERSION.sub("", name) if self.family != "mujoco" else name


@dataclass(frozen=True)
class EnvInfo:
    """What a policy must know about an environment to be built for it."""

    obs_shape: tuple[int, ...]  # one observation; Atari: (84, 84, 4) HWC, channel 3 the newest frame
    obs_dtype: str  # "uint8" for images (the policy scales them to [0, 1]), else "float32"
    n_outputs: int  # network outputs: the size of the action set for "argmax" policies
    output: str  # "argmax" (discrete actions) or "continuous"
    action_names: tuple[str, ...] = ()  # discrete actions by name, e.g. ("NOOP", "FIRE", ...)
    bc_dim: int = 0  # length of an episode's behaviour characteristic (Hard Maze: final (x, y)); 0: none


@dataclass(frozen=True)
class Family:
    """A kind of environment: its names, its preprocessing profiles and the module that runs it."""

    prefix: str  # id prefix: "ALE/" + short name (+ suffix) is the canonical id
    games: Mapping[str, str] | Callable[[], Mapping[str, str]]  # short name -> game key (or a loader of it)
    profiles: tuple[str, ...]  # preprocessing profiles it offers
    default_profile: str  # the one resolve_env picks when none is given
    module: str  # defines env_info(spec) and make_slots(spec, n_slots, max_frames, num_threads)
    default_max_frames: int  # episode cap when a caller gives none, in the family's frame unit
    suffix: str = ""  # id suffix, e.g. "-v0" for the Hard Maze
    versioned: bool = False  # "-vN" is part of a name (Gymnasium ids), not a suffix to ignore
    aliases: Mapping[str, str] | Callable[[], Mapping[str, str]] | None = None  # other name -> short name
    lookup: str | None = None  # module function: any other name -> short name or None

    def names(self) -> Mapping[str, str]:
        return self.games() if callable(self.games) else self.games

    def alias_names(self) -> Mapping[str, str]:
        return self.aliases() if callable(self.aliases) else (self.aliases or {})


def _mujoco_games() -> Mapping[str, str]:
    from deepga_cli.envs.mujoco import GAMES

    return GAMES


def _mujoco_aliases() -> Mapping[str, str]:
    from deepga_cli.envs.mujoco import ALIASES

    return ALIASES


# Profiles played by a module other than their family's: (family, profile) -> module.
# "paper-2018" is the authors' own pipeline (docs/published-genomes.md).
PROFILE_MODULES: Mapping[tuple[str, str], str] = MappingProxyType({
    ("atari", "paper-2018"): "deepga_cli.envs.paper2018",
})

MAZE_GAMES: Mapping[str, str] = MappingProxyType({"HardMaze": "hard-maze", "ImageHardMaze": "image-hard-maze"})
MAZE_PROFILES = ("final-distance", "per-step")  # fitness: minus the final distance, or minus its change each step

FAMILIES: Mapping[str, Family] = MappingProxyType({
    "atari": Family("ALE/", ATARI_GAMES, tuple(dict.fromkeys([*ATARI_PROFILES, "paper-2018"])),
                    ATARI_DEFAULT_PROFILE, "deepga_cli.envs.atari", 20_000),
    "maze": Family("deepga/", MAZE_GAMES, MAZE_PROFILES, MAZE_PROFILES[0], "deepga_cli.envs.maze", 400,
                   suffix="-v0"),
    "mujoco": Family("", _mujoco_games, ("deepga-v1",), "deepga-v1", "deepga_cli.envs.mujoco", 1000,
                     versioned=True, aliases=_mujoco_aliases, lookup="lookup"),
})

_VERSION = re.compile(r"-v\d+$", re.IGNORECASE)  # "ALE/Pong-v5": the suffix picks no settings here


@cache
def _index(family_name: str) -> dict[str, str]:
    """Every accepted spelling of one family's envs, lower-cased -> short name."""
    family = FAMILIES[family_name]
    index: dict[str, str] = {}
    for short, game in family.names().items():
        for key in (short, family.prefix + short, family.prefix + short + family.suffix, game):
            index.setdefault(key.lower(), short)
    for alias, short in family.alias_names().items():
        index.setdefault(alias.lower(), short)
    return index


def _find(name: str) -> tuple[str, str] | None:
    """(family, short name) of a name: exact spellings first, then without a "-vN" suffix, then lookups."""
    typed = name.strip().lower()
    unversioned = _VERSION.sub("", typed)
    for family_name, family in FAMILIES.items():  # in order: Atari and maze names never load gymnasium's list
        hit = _index(family_name).get(typed)
        if hit is None and not family.versioned:
            hit = _index(family_name).get(unversioned)
        if hit is not None:
            return family_name, hit
    for family_name, family in FAMILIES.items():
        if family.lookup:
            short = getattr(importlib.import_module(family.module), family.lookup)(name.strip())
            if short is not None:
                return family_name, short
    return None


def env_names(family: str | None = None) -> list[str]:
    """Short names of every known environment (of one family if given), sorted: the CLI's choices."""
    families = FAMILIES.values() if family is None else [FAMILIES[family]]
    return sorted(short for fam in families for short in fam.names())


def _unknown(name: str) -> UnknownNameError:
    """The error for a name no family knows, with the closest known names."""
    by_lower = {short.lower(): short for short in env_names()}
    typed = _VERSION.sub("", name.strip()).lower().split("/")[-1]
    close = [by_lower[m] for m in difflib.get_close_matches(typed, list(by_lower), n=3, cutoff=0.6)]
    if close:
        hint = " or ".join(repr(c) for c in close)
        return UnknownNameError(f"env {name!r} is not known; did you mean {hint}? (see `deepga envs`)")
    return UnknownNameError(
        f"env {name!r} is not known: it is none of the {len(by_lower)} names deepga knows;"
        " run `deepga envs` to list them"
    )


def resolve_env(name: str, profile: str | None = None) -> EnvSpec:
    """The environment a user named.

    Args:
        name: a short name ("Frostbite"), an ale-py ROM id ("frostbite",
            "ms_pacman") or an id ("ALE/Frostbite", "ALE/Frostbite-v5");
            case-insensitive. A "-vN" suffix is accepted for convenience but
            selects nothing: gymnasium's v5 settings (sticky actions 0.25,
            frame skip 4 without max-pooling) do NOT apply; the profile defines
            the preprocessing.
        profile: preprocessing profile; None picks the family's default
            ("deepga-v1" for Atari).

    Returns:
        The canonical `EnvSpec`, e.g. ``EnvSpec("ALE/Frostbite", "atari", "frostbite", "deepga-v1")``.

    Raises:
        UnknownNameError: the name or the profile is not known; the message
            suggests close names.
    """
    hit = _find(str(name))
    if hit is None:
        raise _unknown(str(name))
    family_name, short = hit
    family = FAMILIES[family_name]
    profile = family.default_profile if profile is None else profile
    if profile not in family.profiles:
        raise UnknownNameError(
            f"profile {profile!r} is not a preprocessing profile of {family_name} env {short!r};"
            f" choose one of {list(family.profiles)}"
        )
    game = family.names().get(short, short)  # a looked-up Gymnasium id is its own key
    return EnvSpec(family.prefix + short + family.suffix, family_name, game, profile)


def _module(spec: EnvSpec):
    """The module that runs `spec`'s family."""
    if spec.family not in FAMILIES:
        raise UnknownNameError(
            f"env family {spec.family!r} of {spec.id!r} is not known; choose one of {list(FAMILIES)}"
        )
    return importlib.import_module(PROFILE_MODULES.get((spec.family, spec.profile), FAMILIES[spec.family].module))


def env_info(spec: EnvSpec) -> EnvInfo:
    """Observation shape and action set of `spec` (loads the game once; cached per game)."""
    return _module(spec).env_info(spec)


def make_slots(spec: EnvSpec, n_slots: int, max_frames: int | None = None, num_threads: int = 1):
    """`n_slots` episode slots of `spec` for an evaluator (Atari "deepga-v1": `SnapshotSlots`).

    `max_frames` caps each episode, in game frames after the reset; None
    takes the family's default (Atari: 20,000, the paper's training cap).
    """
    module = _module(spec)
    if max_frames is None:
        max_frames = FAMILIES[spec.family].default_max_frames
    return module.make_slots(spec, n_slots, max_frames, num_threads)
