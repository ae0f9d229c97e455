"""The env registry: names, canonical specs, errors with suggestions, and the envs layer's imports."""

import ast
import dataclasses
from pathlib import Path

import pytest

from deepga_cli.envs import ATARI_GAMES, FAMILIES, PAPER_ATARI_GAMES, EnvSpec, env_info, env_names, resolve_env
from deepga_cli.errors import ConfigError, UnknownNameError

ENVS_DIR = Path(__file__).resolve().parents[1] / "deepga_cli" / "envs"


def test_the_papers_13_games_are_known():
    assert len(PAPER_ATARI_GAMES) == 13
    for name in PAPER_ATARI_GAMES:
        spec = resolve_env(name)
        assert spec == EnvSpec(f"ALE/{name}", "atari", name.lower(), "deepga-v1")
        assert spec.name == name


def test_every_game_ale_py_ships_is_known():
    from ale_py import roms

    shipped = set(roms.get_all_rom_ids())
    assert set(ATARI_GAMES.values()) == shipped
    assert ATARI_GAMES["Pong"] == "pong" and ATARI_GAMES["MsPacman"] == "ms_pacman"
    assert ATARI_GAMES["TicTacToe3D"] == "tic_tac_toe_3d"  # ale-py's own capitalisation


@pytest.mark.parametrize("name", env_names())
def test_every_listed_name_resolves_to_itself(name):
    spec = resolve_env(name)
    assert spec.name == name
    assert spec.family in FAMILIES
    family = FAMILIES[spec.family]
    assert spec.id == family.prefix + name + family.suffix


@pytest.mark.parametrize("typed", ["Frostbite", "frostbite", "FROSTBITE", "ALE/Frostbite", "ale/frostbite",
                                   "ALE/Frostbite-v5", "Frostbite-v4", " Frostbite "])
def test_spellings_are_case_insensitive_and_canonicalised(typed):
    assert resolve_env(typed) == resolve_env("Frostbite")


def test_rom_ids_with_underscores_resolve():
    assert resolve_env("ms_pacman").id == "ALE/MsPacman"
    assert resolve_env("ALE/MsPacman-v5").game == "ms_pacman"


def test_env_names_are_sorted_unique_and_include_the_paper_games():
    names = env_names()
    assert names == sorted(set(names))
    assert set(PAPER_ATARI_GAMES) <= set(names)
    assert sorted(env_names("atari") + env_names("maze") + env_names("mujoco")) == names
    assert env_names("maze") == ["HardMaze", "ImageHardMaze"]
    assert {"Humanoid-v5", "Humanoid-v4", "Hopper-v5"} <= set(env_names("mujoco"))


@pytest.mark.parametrize("typed,family,env_id", [
    ("HardMaze", "maze", "deepga/HardMaze-v0"), ("deepga/HardMaze-v0", "maze", "deepga/HardMaze-v0"),
    ("imagehardmaze", "maze", "deepga/ImageHardMaze-v0"),
    ("Humanoid", "mujoco", "Humanoid-v5"), ("humanoid-v4", "mujoco", "Humanoid-v4"), ("Hopper", "mujoco", "Hopper-v5"),
    ("ALE/Pong-v5", "atari", "ALE/Pong"),
])
def test_families_resolve_their_own_spellings(typed, family, env_id):
    spec = resolve_env(typed)
    assert (spec.family, spec.id) == (family, env_id)
    assert resolve_env(spec.id) == spec  # the recorded id resolves to itself


def test_a_gymnasium_version_is_kept_for_mujoco_and_ignored_for_atari():
    assert resolve_env("Humanoid-v4") != resolve_env("Humanoid-v5")
    assert resolve_env("Pong-v4") == resolve_env("Pong-v5") == resolve_env("Pong")


def test_unknown_name_suggests_the_close_one():
    with pytest.raises(UnknownNameError) as info:
        resolve_env("Frostbyte")
    assert str(info.value) == "env 'Frostbyte' is not known; did you mean 'Frostbite'? (see `deepga envs`)"
    assert isinstance(info.value, ConfigError) and info.value.exit_code == 2


def test_unknown_id_with_prefix_and_version_still_gets_a_suggestion():
    with pytest.raises(UnknownNameError, match=r"'ALE/Seaquestt-v5' is not known; did you mean 'Seaquest'"):
        resolve_env("ALE/Seaquestt-v5")


def test_unknown_name_without_close_match_says_how_to_list():
    with pytest.raises(UnknownNameError, match=r"env 'qqqqqq' is not known: .* run `deepga envs`"):
        resolve_env("qqqqqq")


def test_unknown_profile_names_the_choices():
    with pytest.raises(UnknownNameError, match=r"profile 'dqn-v0' .* choose one of \['deepga-v1', 'paper-2018'\]"):
        resolve_env("Pong", profile="dqn-v0")
    assert resolve_env("Pong", profile="deepga-v1").profile == "deepga-v1"


def test_env_spec_is_frozen():
    spec = resolve_env("Pong")
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.game = "breakout"


def test_unknown_family_is_an_error_not_a_crash():
    with pytest.raises(UnknownNameError, match="family 'nope'"):
        env_info(EnvSpec("nope/Thing", "nope", "thing", "x"))


def test_families_declare_what_the_dispatch_needs():
    import importlib

    for family in FAMILIES.values():
        module = importlib.import_module(family.module)
        assert callable(module.env_info) and callable(module.make_slots)
        assert family.default_profile in family.profiles


def test_envs_import_no_higher_layer():
    forbidden = ("deepga_cli.genome", "deepga_cli.policies", "deepga_cli.engine", "deepga_cli.cli")
    for path in ENVS_DIR.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert not name.startswith(forbidden), f"{path.name} imports {name}"


def test_each_familys_facts_are_on_its_entry_and_agree_with_its_modules():
    from deepga_cli.envs.atari import PROFILES as ATARI_PROFILES
    from deepga_cli.envs.maze import EPISODE_STEPS, GAMES, PROFILES
    from deepga_cli.policies.registry import ARCHITECTURES

    atari, maze = FAMILIES["atari"], FAMILIES["maze"]
    assert set(atari.profiles) == set(ATARI_PROFILES) | set(atari.profile_modules)  # deepga-v1 defined, paper-2018 moved
    assert (atari.max_frames, atari.test_max_frames) == (20_000, 400_000)  # the paper's caps (Sec. 4.1)
    assert GAMES is maze.names() or dict(GAMES) == dict(maze.names())
    assert PROFILES == maze.profiles and EPISODE_STEPS == maze.max_frames == 400
    for family in FAMILIES.values():
        assert set(family.networks) <= {"image", "vector"} and set(family.networks.values()) <= set(ARCHITECTURES)
        assert family.test_max_frames >= family.max_frames and family.start


def test_listing_names_loads_no_family_module():
    import subprocess
    import sys

    code = ("import sys; from deepga_cli.envs import env_names, resolve_env; env_names('atari'); resolve_env('Pong');"
            " print(sorted(m for m in ('gymnasium', 'ale_py', 'torch', 'deepga_cli.envs.maze') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
