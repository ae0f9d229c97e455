"""Genomes as the paper's authors published them: plain seed lists (Such et al. 2018, Sec. 3.1).

Their released genomes are JSON lists, ``[i0, [offset, power], ...]``: the
init offset, then one ``[offset, mutation_power]`` pair per generation, oldest
first (``docs/published-genomes.md``, "Genome as released").
Offsets index the paper's noise table (``RandomState(123).randn(250M)``,
float32) directly; the init is "scaled" (std 1.0 hidden, 0.1 output, biases 0)
and every parameter is mutated, which is exactly `deepga_cli.genome.decode`.

This module only parses and converts; it knows nothing of environments or
policies: the caller passes the `Architecture` (the "large" Atari net for the
game's minimal action set) and the environment record.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from deepga_cli.errors import DgaSeedRangeError, SeedListError
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.dga import GenomeFile
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseIdentity

PROFILE = "paper-2018"  # the preprocessing the published genomes were played with
EXAMPLE = "[157822315, [94987453, 0.002], [61990409, 0.002]]"
# The published init rule (published_genomes.md, "Decoding"): what an imported architecture must say.
PUBLISHED_INIT = {"init": "scaled", "std_hidden": 1.0, "std_out": 0.1}


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _short(x, limit: int = 60) -> str:
    r = json.dumps(x) if isinstance(x, (list, dict, int, float, str, bool)) or x is None else repr(x)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def parse_seed_list(obj, source: str = "seed list") -> Genome:
    """The `Genome` of a published seed list (already parsed from JSON).

    Args:
        obj: ``[i0, [offset, power], ...]``: an integer, then pairs of an
            integer and a finite number >= 0.
        source: how errors name the input (e.g. the file path).

    Returns:
        The genome, sigmas rounded to float32 (the value the decoder uses).

    Raises:
        SeedListError: naming the element, the rule, the value and the fix.
    """
    fix = f"a published genome is a JSON list like {EXAMPLE}"

    def bad(msg: str) -> SeedListError:
        return SeedListError(f"{source}: {msg}; {fix}")

    if not isinstance(obj, list):
        raise bad(f"must be a JSON list, got {type(obj).__name__} {_short(obj)}")
    if not obj:
        raise bad("is empty (it needs at least the init offset)")
    if not _is_int(obj[0]):
        raise bad(f"element 0 (the init offset) must be an integer, got {_short(obj[0])}")
    if obj[0] < 0:
        raise bad(f"element 0 (the init offset) must be >= 0, got {obj[0]}")
    offsets, sigmas = [], []
    for j, pair in enumerate(obj[1:], start=1):
        if not (isinstance(pair, list) and len(pair) == 2 and _is_int(pair[0]) and _is_number(pair[1])):
            raise bad(f"element {j} must be a pair [offset, mutation_power] of an integer and a number, got {_short(pair)}")
        offset, power = pair
        if offset < 0:
            raise bad(f"element {j}: offset must be >= 0, got {offset}")
        with np.errstate(over="ignore"):
            p32 = float(np.float32(power))
        if not (math.isfinite(power) and math.isfinite(p32)) or power < 0:
            raise bad(f"element {j}: mutation_power must be a finite number >= 0 (as a float32), got {_short(power)}")
        offsets.append(offset)
        sigmas.append(power)
    return Genome(obj[0], tuple(offsets), tuple(sigmas))


def load_seed_list(path) -> Genome:
    """Read and parse a published seed list file (JSON)."""
    path = Path(path)
    try:
        obj = json.loads(path.read_text(encoding="utf-8"), parse_constant=lambda name: _no_constant(path, name))
    except UnicodeDecodeError as e:
        raise SeedListError(f"{path}: is not UTF-8 text ({e.reason} at byte {e.start}); pass the JSON seed list") from None
    except RecursionError:
        raise SeedListError(f"{path}: is nested too deeply to be a seed list; a published genome is a flat JSON list"
                            f" like {EXAMPLE}") from None
    except json.JSONDecodeError as e:
        raise SeedListError(
            f"{path}: is not valid JSON ({e.msg} at line {e.lineno} column {e.colno});"
            f" a published genome is a JSON list like {EXAMPLE}"
        ) from None
    except ValueError as e:  # e.g. an integer of more digits than Python parses
        raise SeedListError(f"{path}: is not a valid seed list ({_short(str(e), 120)}); a published genome is a"
                            f" JSON list like {EXAMPLE}") from None
    return parse_seed_list(obj, str(path))


def _no_constant(path: Path, name: str):
    raise SeedListError(f"{path}: holds {name}, which is not a finite number; mutation powers must be finite numbers >= 0")


def to_seed_list(genome: Genome) -> list:
    """The published form of `genome`: ``[i0, [offset, power], ...]`` (powers as float32 values)."""
    return [genome.init] + [[o, s] for o, s in genome.mutations]


def check_range(genome: Genome, n_params: int, table_length: int, source: str = "seed list") -> None:
    """Raise DgaSeedRangeError unless every window ``[offset, offset + N)`` lies in the table."""
    limit = table_length - n_params
    if limit < 0:
        raise DgaSeedRangeError(
            f"{source}: the network has {n_params:,} parameters but the noise table only {table_length:,} values;"
            " use the paper's table (250,000,000 values)"
        )
    seeds = [("init offset", genome.init)] + [(f"mutation {j} offset", o) for j, o in enumerate(genome.offsets, 1)]
    for what, o in seeds:
        if not 0 <= o <= limit:
            raise DgaSeedRangeError(
                f"{source}: {what} {o:,} is out of range: offsets must be in [0, {limit:,}] for a network of"
                f" {n_params:,} parameters in a table of {table_length:,} values; check the list is for this"
                " network (the game's minimal action count) and the paper's table"
            )


def check_published_init(arch: Architecture) -> None:
    """Raise SeedListError unless `arch` initialises as the published genomes did."""
    got = {"init": arch.init, "std_hidden": arch.std_hidden, "std_out": arch.std_out}
    if got != PUBLISHED_INIT:
        raise SeedListError(
            f"architecture {arch.name!r} initialises with {got}, but published genomes need {PUBLISHED_INIT};"
            " build it with the registry's defaults"
        )


def import_genome(genome: Genome, arch: Architecture, noise: NoiseIdentity, env_id: str,
                  profile: str = PROFILE, meta: dict | None = None, source: str = "seed list") -> GenomeFile:
    """A `GenomeFile` for a published genome, after checking its init rule and offset range.

    Args:
        genome: from `parse_seed_list` / `load_seed_list`.
        arch: the network it decodes into (e.g. ``atari_large(n_outputs=18)`` for Frostbite).
        noise: identity of the table its offsets index (the paper's).
        env_id: canonical environment id, e.g. ``"ALE/Frostbite"``.
        profile: the preprocessing it is played with ("paper-2018").
        meta: provenance recorded in the file.
        source: how errors name the input.

    Returns:
        The genome file, ready for `deepga_cli.genome.dga.write`.
    """
    check_published_init(arch)
    check_range(genome, arch.n_params, noise.length, source)
    return GenomeFile(genome, noise, arch, {"id": env_id, "profile": profile}, meta=dict(meta or {}))
