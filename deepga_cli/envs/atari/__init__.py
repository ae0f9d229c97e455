"""Atari through ale-py (Such et al. 2018, Sec. 4.1): the family's hooks and its slot kinds.

- `ale`: ale-py, the ROMs and the "deepga-v1" profile;
- `vector`: `AtariSlots` on ale-py's C++ vector env, and `play_episode`;
- `snapshot`: `SnapshotSlots`, the same bytes reset by snapshot (what training plays);
- `paper2018`: `PaperSlots`, the authors' own pipeline (profile "paper-2018").

The family's facts (names, profiles, caps, default network) are its entry in
`deepga_cli.envs.registry.FAMILIES`.
"""

from __future__ import annotations

from deepga_cli.envs.atari.ale import PROFILES, AtariProfile, action_names, profile_of
from deepga_cli.envs.atari.snapshot import SnapshotSlots, available, noop_count
from deepga_cli.envs.atari.vector import DEFAULT_MAX_FRAMES, AtariSlots, EpisodeRecord, play_episode
from deepga_cli.envs.base import EnvInfo, EnvSpec

__all__ = [
    "PROFILES", "AtariProfile", "AtariSlots", "EpisodeRecord", "SnapshotSlots", "env_info", "make_slots",
    "play_episode", "noop_count",
]


def env_info(spec: EnvSpec) -> EnvInfo:
    """Observation shape and action set of an Atari `spec`."""
    p = profile_of(spec)
    names = action_names(spec.game, p.full_action_space)
    return EnvInfo((p.obs_size, p.obs_size, p.stack_frames), "uint8", len(names), "argmax", names)


def make_slots(spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1):
    """The family hook `deepga_cli.envs.make_slots` calls for Atari specs.

    "deepga-v1" gets `SnapshotSlots`: the same bytes as `AtariSlots`
    (tests/test_envs_snapshot.py), without the ROM reload per episode. Without
    OpenCV (it resizes the frames there) it falls back to `AtariSlots`:
    slower, same trajectories.
    """
    if spec.profile == "deepga-v1" and available():
        return SnapshotSlots(spec, n_slots, max_frames, num_threads)
    return AtariSlots(spec, n_slots, max_frames, num_threads)
