"""The environments deepga knows, by name: one registry for the CLI, the tests and the docs.

Such et al. 2018 (Sec. 4.1) trained on 13 Atari games; every other game that
ale-py ships works the same way. An `EnvSpec` names one environment and its
preprocessing profile; `resolve_env` turns what a user typed into one, and
`env_info` / `make_slots` dispatch on its family.

A family is one entry in `FAMILIES`: its names, its profiles and the module
that builds its slots. Only ``"atari"`` exists now; ``"mujoco"`` (Humanoid)
and ``"maze"`` (Image Hard Maze) are added by giving them an entry and a module
with the same two functions, ``env_info(spec)`` and
``make_slots(spec, n_slots, max_frames, num_threads)``.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import json
import re
from collections.abc import Mapping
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

    id: str  # canonical id, e.g. "ALE/Frostbite"; what .dga files and run configs record
    family: str  # "atari" for now ("mujoco", "maze" later): the module that builds its slots
    game: str  # the family's own key: ale-py's ROM id for Atari, e.g. "frostbite"
    profile: str = ATARI_DEFAULT_PROFILE  # preprocessing profile name, e.g. "deepga-v1"

    @property
    def name(self) -> str:
        """The short name, e.g. "Frostbite"."""
        return self.id.split("/", 1)[-1]


@dataclass(frozen=True)
class EnvInfo:
    """What a policy must know about an environment to be built for it."""

    obs_shape: tuple[int, ...]  # one observation; Atari: (84, 84, 4) HWC, channel 3 the newest frame
    obs_dtype: str  # "uint8" for images (the policy scales them to [0, 1]), else "float32"
    n_outputs: int  # network outputs: the size of the action set for "argmax" policies
    output: str  # "argmax" (discrete actions) or "continuous"
    action_names: tuple[str, ...] = ()  # discrete actions by name, e.g. ("NOOP", "FIRE", ...)


@dataclass(frozen=True)
class Family:
    """A kind of environment: its names, its preprocessing profiles and the module that runs it."""

    prefix: str  # id prefix: "ALE/" + short name is the canonical id
    games: Mapping[str, str]  # short name -> the family's game key
    profiles: tuple[str, ...]  # preprocessing profiles it offers
    default_profile: str  # the one resolve_env picks when none is given
    module: str  # defines env_info(spec) and make_slots(spec, n_slots, max_frames, num_threads)
    default_max_frames: int  # episode cap when a caller gives none, in the family's frame unit


# Profiles played by a module other than their family's: (family, profile) -> module.
# "paper-2018" is the authors' own pipeline (shared/reference/published_genomes.md).
PROFILE_MODULES: Mapping[tuple[str, str], str] = MappingProxyType({
    ("atari", "paper-2018"): "deepga_cli.envs.paper2018",
})

FAMILIES: Mapping[str, Family] = MappingProxyType({
    "atari": Family("ALE/", ATARI_GAMES, tuple(dict.fromkeys([*ATARI_PROFILES, "paper-2018"])),
                    ATARI_DEFAULT_PROFILE, "deepga_cli.envs.atari", 20_000),
})

_VERSION = re.compile(r"-v\d+$", re.IGNORECASE)  # "ALE/Pong-v5": the suffix picks no settings here


@cache
def _index() -> dict[str, tuple[str, str]]:
    """Every accepted spelling, lower-cased -> (family, short name)."""
    index: dict[str, tuple[str, str]] = {}
    for family_name, family in FAMILIES.items():
        for short, game in family.games.items():
            for key in (short, family.prefix + short, game):
                index.setdefault(key.lower(), (family_name, short))
    return index


def env_names(family: str | None = None) -> list[str]:
    """Short names of every known environment (of one family if given), sorted: the CLI's choices."""
    families = FAMILIES.values() if family is None else [FAMILIES[family]]
    return sorted(short for fam in families for short in fam.games)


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
    hit = _index().get(_VERSION.sub("", str(name).strip()).lower())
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
    return EnvSpec(family.prefix + short, family_name, family.games[short], profile)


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
