"""The environments deepga knows, by name: one registry for the CLI, the tests and the docs.

Such et al. 2018 trained on 13 Atari games (Sec. 4.1), the Image Hard Maze
(Sec. 4.3) and Humanoid (SI); deepga plays those and any other Gymnasium env.
A family is one entry in `FAMILIES`, and states its facts there, once: its
names, its preprocessing profiles, its episode caps, how its test episodes
start and the default network for its observations. The module it names
defines ``env_info(spec)`` and ``make_slots(spec, n_slots, max_frames,
num_threads)``; this module loads it by name when first needed, so listing
names never imports ale-py, gymnasium or torch.

- ``"atari"``: the games ale-py ships ("Frostbite", "ALE/Frostbite"; a "-vN"
  suffix is accepted and selects nothing);
- ``"maze"``: the Hard Maze (``deepga/HardMaze-v0``, ``deepga/ImageHardMaze-v0``),
  which `deepga_cli.envs.maze` registers with Gymnasium under those ids;
- ``"mujoco"``: Gymnasium's MuJoCo tasks by their Gymnasium ids, the version
  meaning what it means there ("Humanoid-v4" observes 376 numbers, "Humanoid"
  is the newest, v5, with 348);
- ``"gymnasium"``: any other registered Gymnasium id ("CartPole-v1",
  "Pendulum-v1") and ``module:Id`` for a user's own env (Gymnasium's
  convention: the module is imported, which registers the id).
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import json
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from types import MappingProxyType

from deepga_cli.envs.base import EnvInfo, EnvSpec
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


def _gym_table(name: str) -> Callable[[], Mapping[str, str]]:
    """A loader of one of `deepga_cli.envs.gym`'s name tables (it reads Gymnasium's registry: ~0.2 s)."""
    def load() -> Mapping[str, str]:
        return getattr(importlib.import_module("deepga_cli.envs.gym"), name)

    return load


@dataclass(frozen=True)
class Family:
    """A kind of environment and its facts, stated once: names, profiles, caps, test starts, default networks."""

    prefix: str  # id prefix: "ALE/" + short name (+ suffix) is the canonical id
    games: Mapping[str, str] | Callable[[], Mapping[str, str]]  # short name -> game key (or a loader of it)
    profiles: tuple[str, ...]  # preprocessing profiles it offers; the first is the default
    module: str  # defines env_info(spec) and make_slots(spec, n_slots, max_frames, num_threads)
    max_frames: int  # cap of a training episode when a caller gives none, in the family's frame unit
    test_max_frames: int  # cap of a test episode (`deepga eval`, the end of `deepga train`)
    start: str  # how an episode starts, for messages
    networks: Mapping[str, str]  # "image" / "vector" -> the network (`--arch` name) a run gets by default
    suffix: str = ""  # id suffix, e.g. "-v0" for the Hard Maze
    versioned: bool = False  # "-vN" is part of a name (Gymnasium ids), not a suffix to ignore
    aliases: Mapping[str, str] | Callable[[], Mapping[str, str]] | None = None  # other name -> short name
    lookup: str | None = None  # function of `module`: any other name -> short name, or None
    profile_modules: Mapping[str, str] = field(default_factory=dict)  # profiles played by another module

    @property
    def default_profile(self) -> str:
        """The profile `resolve_env` picks when none is given."""
        return self.profiles[0]

    def names(self) -> Mapping[str, str]:
        return self.games() if callable(self.games) else self.games

    def alias_names(self) -> Mapping[str, str]:
        return self.aliases() if callable(self.aliases) else (self.aliases or {})

    def env_id(self, short: str) -> str:
        """The canonical id of one of its envs: prefix + short name + suffix."""
        return self.prefix + short + self.suffix


FAMILIES: Mapping[str, Family] = MappingProxyType({
    # Sec. 4.1: 20,000-frame training episodes, 400,000-frame test episodes (the paper's caps);
    # "paper-2018" is the authors' own pipeline (deepga_cli/envs/atari/paper2018.py).
    "atari": Family("ALE/", ATARI_GAMES, ("deepga-v1", "paper-2018"), "deepga_cli.envs.atari", 20_000, 400_000,
                    "up to 30 random no-ops", MappingProxyType({"image": "atari-large"}),
                    profile_modules=MappingProxyType({"paper-2018": "deepga_cli.envs.atari.paper2018"})),
    # Lehman & Stanley's 400-step episodes; fitness minus the final distance, or minus its change each step.
    "maze": Family("deepga/", MappingProxyType({"HardMaze": "hard-maze", "ImageHardMaze": "image-hard-maze"}),
                   ("final-distance", "per-step"), "deepga_cli.envs.maze", 400, 400, "deterministic start",
                   MappingProxyType({"vector": "mlp-small", "image": "atari-large"}), suffix="-v0"),
    # The 1,000-step limit of the MuJoCo locomotion tasks; the paper's Humanoid policy is the 2 x 256 MLP.
    "mujoco": Family("", _gym_table("MUJOCO_IDS"), ("deepga-v1",), "deepga_cli.envs.gym", 1000, 1000,
                     "seeded random start", MappingProxyType({"vector": "mlp", "image": "conv-small"}),
                     versioned=True, aliases=_gym_table("MUJOCO_ALIASES")),
    # Anything else Gymnasium registers; the registered time limit caps episodes as well.
    "gymnasium": Family("", MappingProxyType({}), ("deepga-v1",), "deepga_cli.envs.gym", 1000, 1000,
                        "seeded random start", MappingProxyType({"vector": "mlp", "image": "conv-small"}),
                        versioned=True, lookup="lookup"),
})


_VERSION = re.compile(r"-v\d+$", re.IGNORECASE)  # "ALE/Pong-v5": the suffix picks no settings for Atari


def _unversioned(name: str) -> str:
    """`name` without a "-vN" suffix: "ALE/Pong-v5" -> "ALE/Pong"."""
    return _VERSION.sub("", name)


@cache
def _index(family_name: str) -> dict[str, str]:
    """Every accepted spelling of one family's envs, lower-cased -> short name."""
    family = FAMILIES[family_name]
    index: dict[str, str] = {}
    for short, game in family.names().items():
        for key in (short, family.prefix + short, family.env_id(short), game):
            index.setdefault(key.lower(), short)
    for alias, short in family.alias_names().items():
        index.setdefault(alias.lower(), short)
    return index


def _find(name: str) -> tuple[str, str] | None:
    """(family, short name) of a name: exact spellings first, then without a "-vN" suffix, then lookups."""
    typed = name.strip().lower()
    unversioned = _unversioned(typed)
    for family_name, family in FAMILIES.items():  # in order: Atari and maze names never load gymnasium's list
        if ":" in typed and not family.lookup:
            continue  # "module:Id" is Gymnasium's spelling of a user's env: only a lookup knows it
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
    """Short names of every listed environment (of one family if given), sorted: the CLI's choices."""
    families = FAMILIES.values() if family is None else [FAMILIES[family]]
    return sorted(short for fam in families for short in fam.names())


def env_aliases(family: str) -> list[str]:
    """The other names of a family's envs, sorted: MuJoCo's unversioned names ("Humanoid" for the newest version)."""
    return sorted(FAMILIES[family].alias_names())


def _unknown(name: str) -> UnknownNameError:
    """The error for a name no family knows, with the closest known names."""
    by_lower = {short.lower(): short for short in env_names()}
    typed = _unversioned(name.strip()).lower().split("/")[-1]
    close = [by_lower[m] for m in difflib.get_close_matches(typed, list(by_lower), n=3, cutoff=0.6)]
    if close:
        hint = " or ".join(repr(c) for c in close)
        return UnknownNameError(f"env {name!r} is not known; did you mean {hint}? (see `deepga envs`)")
    return UnknownNameError(
        f"env {name!r} is not known: it is none of the {len(by_lower)} names deepga lists nor a registered"
        " Gymnasium id; run `deepga envs` to list them, or name your own env as module:Id"
    )


def resolve_env(name: str, profile: str | None = None) -> EnvSpec:
    """The environment a user named.

    Args:
        name: a short name ("Frostbite"), an ale-py ROM id ("frostbite",
            "ms_pacman"), an id ("ALE/Frostbite", "Humanoid-v5",
            "CartPole-v1"; case-insensitive) or ``module:Id`` (the module is
            imported, which registers Id with Gymnasium). For Atari a "-vN"
            suffix is accepted but selects nothing: gymnasium's v5 settings
            (sticky actions 0.25, frame skip 4 without max-pooling) do NOT
            apply; the profile defines the preprocessing.
        profile: preprocessing profile; None picks the family's default
            ("deepga-v1" for Atari).

    Returns:
        The canonical `EnvSpec`, e.g. ``EnvSpec("ALE/Frostbite", "atari", "frostbite", "deepga-v1")``.

    Raises:
        UnknownNameError: the name or the profile is not known; the message
            suggests close names.
        EnvError: a registered Gymnasium id deepga cannot play (its spaces).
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
    return EnvSpec(family.env_id(short), family_name, game, profile)


def family_of(spec: EnvSpec) -> Family:
    """The registry entry of `spec`'s family, or an UnknownNameError naming the families."""
    if spec.family not in FAMILIES:
        raise UnknownNameError(
            f"env family {spec.family!r} of {spec.id!r} is not known; choose one of {list(FAMILIES)}"
        )
    return FAMILIES[spec.family]


def _module(spec: EnvSpec):
    """The module that runs `spec`'s family (and profile)."""
    family = family_of(spec)
    return importlib.import_module(family.profile_modules.get(spec.profile, family.module))


def env_info(spec: EnvSpec) -> EnvInfo:
    """Observation shape and action set of `spec` (loads the game once; cached per game)."""
    return _module(spec).env_info(spec)


def default_network(spec: EnvSpec, info: EnvInfo) -> str:
    """The `--arch` a run of `spec` gets when none is named: the family's net for images or for vectors."""
    networks = family_of(spec).networks
    return networks["image" if info.observes_images else "vector"]


def eval_max_frames(spec: EnvSpec) -> int:
    """The cap of a test episode of `spec`: Atari 400,000 game frames (the paper), else the training cap."""
    return family_of(spec).test_max_frames


def make_slots(spec: EnvSpec, n_slots: int, max_frames: int | None = None, num_threads: int = 1):
    """`n_slots` episode slots of `spec` for an evaluator (Atari "deepga-v1": `SnapshotSlots`).

    `max_frames` caps each episode, in game frames after the reset; None
    takes the family's default (Atari: 20,000, the paper's training cap).
    """
    module = _module(spec)
    if max_frames is None:
        max_frames = family_of(spec).max_frames
    return module.make_slots(spec, n_slots, max_frames, num_threads)
