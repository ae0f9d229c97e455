"""Atari slots: determinism, slot independence, frame counting, the cap, unclipped rewards, errors.

Each seeded reset reloads the ROM (~0.2 s), so the tests use few slots and
short caps. Trajectories are compared exactly, step by step.
"""

import numpy as np
import pytest

from deepga_cli.envs import env_info, make_slots, resolve_env
from deepga_cli.envs.atari.snapshot import SnapshotSlots, available
from deepga_cli.envs.atari import AtariSlots, play_episode
from deepga_cli.errors import EnvError

FROSTBITE = resolve_env("Frostbite")
ASTERIX = resolve_env("Asterix")  # random play scores 50 within a few steps and dies within ~1,000 frames
PONG = resolve_env("Pong")


def _policy(seed: int, n_actions: int):
    """A deterministic policy of (episode seed, step index, observation): trajectories diverge at once if obs do."""
    table = np.random.default_rng(seed).integers(0, n_actions, size=200_000)

    def act(t: int, obs: np.ndarray) -> int:
        return int((table[t] + int(obs[..., 3].sum())) % n_actions)

    return act


def _alone(spec, seed, max_frames, n_actions):
    """`play_episode` with the test policy."""
    act, t = _policy(seed, n_actions), [0]

    def policy(obs):
        t[0] += 1
        return act(t[0] - 1, obs)

    return play_episode(spec, seed, policy, max_frames=max_frames, keep_obs=True)


def _assert_same(a, b):
    """Two episode records are identical, step by step."""
    assert a.noop_frames == b.noop_frames
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.rewards, b.rewards)
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.observations, b.observations)


@pytest.fixture(scope="module")
def pong4():
    slots = AtariSlots(PONG, 4, max_frames=400)
    yield slots
    slots.close()


def test_minimal_action_sets():
    assert env_info(FROSTBITE).n_outputs == 18
    info = env_info(PONG)
    assert info.n_outputs == 6 and info.action_names[:2] == ("NOOP", "FIRE")
    assert info.obs_shape == (84, 84, 4) and info.obs_dtype == "uint8" and info.output == "argmax"


def test_same_seed_replays_exactly_and_another_seed_differs():
    first = _alone(FROSTBITE, 1, 600, 18)
    again = _alone(FROSTBITE, 1, 600, 18)
    _assert_same(first, again)
    assert first.observations.shape == (len(first.frames) + 1, 84, 84, 4)
    other = _alone(FROSTBITE, 2, 600, 18)
    assert other.noop_frames != first.noop_frames  # 12 vs 13 no-op frames
    assert other.frames[0] == other.noop_frames + 4 and first.frames[0] == first.noop_frames + 4
    n = min(len(other.observations), len(first.observations))
    assert not np.array_equal(other.observations[:n], first.observations[:n])  # the game runs 1 frame apart


class _Run:
    """One episode being played in a slot, recorded step by step."""

    def __init__(self, slot, seed, obs, noops):
        self.slot, self.seed, self.noops = slot, seed, noops
        self.policy = _policy(seed, 9)
        self.actions, self.rewards, self.frames, self.observations = [], [], [], [obs.copy()]


def test_episode_is_independent_of_slot_time_and_neighbours():
    seed, cap = 4242, 1200
    alone = _alone(ASTERIX, seed, cap, 9)  # the reference: alone, slot 0 of a fresh one-slot instance
    assert len(alone.frames) * 4 < cap  # ends by game over, so the neighbours below refill mid-run
    fillers = iter(range(100, 200))
    runs: dict[int, _Run] = {}  # slot -> episode in progress
    finished = []  # runs of `seed`, in the order they ended
    starts_of_seed = 0
    obs = np.zeros((4, 84, 84, 4), np.uint8)
    with AtariSlots(ASTERIX, 4, max_frames=cap, num_threads=2) as slots:
        for step in range(5000):
            new = []
            for s in range(4):
                if s in runs or (s == 3 and step < 25):
                    continue
                # `seed` starts in slot 3 at step 25 while 0-2 are mid-episode, then again in slot 0
                # once that slot's first episode has ended (a reused slot, a later time)
                if (s == 3 and starts_of_seed == 0) or (s == 0 and starts_of_seed == 1):
                    new.append((s, seed))
                    starts_of_seed += 1
                else:
                    new.append((s, next(fillers)))
            if new:
                idx = np.array([s for s, _ in new])
                obs[idx] = slots.reset_slots(idx, np.array([x for _, x in new], dtype=np.uint32))
                for s, x in new:
                    runs[s] = _Run(s, x, obs[s], int(slots.noop_frames[s]))
            actions = np.array([runs[s].policy(len(runs[s].actions), obs[s]) if s in runs else 0 for s in range(4)])
            obs, rewards, done, frames = slots.step(actions)
            for s, run in list(runs.items()):
                run.actions.append(actions[s])
                run.rewards.append(rewards[s])
                run.frames.append(frames[s])
                run.observations.append(obs[s].copy())
                if done[s]:
                    del runs[s]
                    if run.seed == seed:
                        finished.append(run)
            if len(finished) == 2:
                break
    assert sorted(run.slot for run in finished) == [0, 3]
    for run in finished:
        assert run.noops == alone.noop_frames
        np.testing.assert_array_equal(run.actions, alone.actions)
        np.testing.assert_array_equal(run.rewards, alone.rewards)
        np.testing.assert_array_equal(run.frames, alone.frames)
        np.testing.assert_array_equal(np.stack(run.observations), alone.observations)


def test_frame_cap_counts_game_frames_after_the_reset():
    for cap in (400, 402):
        rec = play_episode(FROSTBITE, 3, lambda obs: 0, max_frames=cap)  # NOOP: Frostbite outlives 402 frames
        assert rec.total_frames - rec.noop_frames == cap
        assert rec.frames[0] == rec.noop_frames + 4
        assert len(rec.frames) == -(-cap // 4)
        assert rec.frames[-1] == (cap % 4 or 4)  # the last step stops at the cap


def test_rewards_are_unclipped():
    rec = _alone(ASTERIX, 5, 400, 9)
    assert rec.rewards.max() > 1  # Asterix pays 50 per object; clipped it would be 1
    assert rec.total_reward == rec.rewards.sum() >= 50


def test_noop_count_comes_from_the_seed(pong4):
    obs = pong4.reset_slots(np.array([3, 0, 1, 2]), np.array([3, 0, 1, 2]))
    noops = pong4.noop_frames.copy()
    assert noops.tolist() == [16, 12, 13, 16]  # seeds 0..3: ale-py's std::mt19937 draw, uniform 0..29
    assert ((0 <= noops) & (noops <= 29)).all() and len(set(noops.tolist())) > 1
    assert (obs[..., :3] == 0).all() and (obs[..., 3] > 0).any(axis=(1, 2)).all()  # 3 zero frames + first
    _, _, done, frames = pong4.step(np.zeros(4, np.int64))
    np.testing.assert_array_equal(frames[[1, 2, 3, 0]], noops[[1, 2, 3, 0]] + 4)
    assert not done.any()
    pong4.reset_slots(np.array([0]), np.array([2**31 + 1]))  # ale-py sees seed % 2**31
    assert pong4.noop_frames[0] == 12


def test_newest_frame_is_channel_3(pong4):
    before = pong4.reset_slots(np.arange(4), np.arange(4))
    after, _, _, _ = pong4.step(np.full(4, 2, np.int64))
    np.testing.assert_array_equal(after[..., :3], before[..., 1:])
    assert after.shape == (4, 84, 84, 4) and after.dtype == np.uint8
    kept = after.copy()
    pong4.step(np.full(4, 3, np.int64))
    np.testing.assert_array_equal(after, kept)  # a step never overwrites an earlier step's observations


def test_idle_slots_report_nothing_and_a_done_slot_goes_idle():
    with AtariSlots(PONG, 3, max_frames=40) as slots:
        slots.reset_slots(np.array([1]), np.array([9]))  # slots 0 and 2 never start
        total = 0
        for _ in range(10):
            _, rewards, done, frames = slots.step(np.zeros(3, np.int64))
            assert (frames[[0, 2]] == 0).all() and (rewards[[0, 2]] == 0).all() and not done[[0, 2]].any()
            total += frames[1]
        assert done[1] and total == 40 + slots.noop_frames[1]  # the cap: 10 steps of 4 frames, plus no-ops
        assert slots.active.tolist() == [False, False, False]
        _, rewards, done, frames = slots.step(np.zeros(3, np.int64))  # ale-py autoresets it; we report nothing
        assert not frames.any() and not rewards.any() and not done.any()


def test_bad_inputs_raise_instead_of_hanging(pong4):
    with pytest.raises(EnvError, match=r"must be in \[0, 5\]"):
        pong4.step(np.array([0, 0, 6, 0]))  # ale-py itself deadlocks on an out-of-range action
    with pytest.raises(EnvError, match="shape"):
        pong4.step(np.zeros(3, np.int64))
    with pytest.raises(EnvError, match="distinct"):
        pong4.reset_slots(np.array([1, 1]), np.array([1, 2]))
    with pytest.raises(EnvError, match=r"\[0, 2\*\*32\)"):
        pong4.reset_slots(np.array([1]), np.array([-1]))
    with pytest.raises(EnvError, match=r"\[0, 2\*\*32\)"):
        pong4.reset_slots(np.array([1]), np.array([2**32]))
    with pytest.raises(EnvError, match=r"\[0, 3\]"):
        pong4.reset_slots(np.array([4]), np.array([1]))
    with pytest.raises(EnvError, match="n_slots"):
        AtariSlots(PONG, 0)
    assert pong4.reset_slots(np.array([], np.int64), np.array([], np.int64)).shape == (0, 84, 84, 4)


def test_make_slots_dispatches_and_close_is_final():
    slots = make_slots(PONG, 1, 400)
    assert isinstance(slots, SnapshotSlots if available() else AtariSlots) and slots.n_actions == 6 and slots.max_frames == 400
    assert slots.obs_shape == (84, 84, 4) and slots.obs_dtype == np.uint8
    slots.close()
    slots.close()
    with pytest.raises(EnvError, match="closed"):
        slots.step(np.zeros(1, np.int64))
