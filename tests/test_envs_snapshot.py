"""SnapshotSlots against AtariSlots: the same seeds and actions give the same bytes, step by step.

`AtariSlots` (ale-py's C++ vector env, a ROM reload per episode) is the
reference; `SnapshotSlots` restores a per-no-op-count snapshot instead. The
runs below play both in lockstep with observation-dependent actions (so any
difference in an observation changes every later action), refill slots as
episodes end and once mid-episode, and cover episodes ended by game over and
by the frame cap (with a cap that is not a multiple of the frame skip).
"""

import numpy as np
import pytest

from deepga_cli.envs import make_slots, resolve_env
from deepga_cli.envs.atari.snapshot import SnapshotSlots, _noop_count_slow, noop_count
from deepga_cli.envs.atari import AtariSlots
from deepga_cli.errors import EnvError

pytest.importorskip("cv2")

# game -> (cap in frames, how its episodes must end under this play): random play loses Breakout and
# Asterix within ~100-300 steps; the others outlive these caps (not multiples of 4: a short last step)
GAMES = {
    "Breakout": (20_000, "game over"), "Asterix": (20_000, "game over"), "Seaquest": (601, "cap"),
    "Frostbite": (402, "cap"), "Pong": (601, "cap"), "Skiing": (519, "cap"), "Enduro": (601, "cap"),
    "Venture": (443, "cap"),
}


def _actions(rng, n_actions, obs):
    """Random actions shifted by the newest frame: trajectories diverge at once if observations do."""
    return ((rng.integers(0, n_actions, len(obs)) + obs[..., 3].sum(axis=(1, 2))) % n_actions).astype(np.int64)


def _assert_equal_results(ref, new, active):
    for name, a, b in zip(("obs", "rewards", "done", "frames"), ref, new):
        np.testing.assert_array_equal(a[active], b[active], err_msg=name)


@pytest.mark.parametrize("game", list(GAMES))
def test_same_bytes_as_atari_slots_step_by_step(game):
    cap, ending = GAMES[game]
    spec, n = resolve_env(game), 2
    rng = np.random.default_rng(sum(map(ord, game)))
    seeds = iter(rng.integers(0, 2**32, 1000, dtype=np.uint64).tolist())
    ends = {"game over": 0, "cap": 0}
    totals = np.zeros(n, np.int64)
    with AtariSlots(spec, n, max_frames=cap, num_threads=2) as ref, SnapshotSlots(spec, n, max_frames=cap) as new:
        assert new.n_actions == ref.n_actions and new.obs_shape == ref.obs_shape and new.obs_dtype == ref.obs_dtype

        def refill(slots):
            sd = np.array([next(seeds) for _ in slots], dtype=np.uint64)
            a, b = ref.reset_slots(slots, sd), new.reset_slots(slots, sd)
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(ref.noop_frames[slots], new.noop_frames[slots])
            assert [noop_count(int(s)) for s in sd] == new.noop_frames[slots].tolist()
            totals[slots] = 0
            return a

        obs = refill(np.array([1, 0]))
        for t in range(400):
            active = ref.active
            np.testing.assert_array_equal(active, new.active)
            actions = _actions(rng, ref.n_actions, obs)
            result = ref.step(actions)
            _assert_equal_results(result, new.step(actions), active)
            obs, _, done, frames = result
            totals += frames
            for slot in np.flatnonzero(done):
                ends["cap" if totals[slot] - ref.noop_frames[slot] == cap else "game over"] += 1
            if ends[ending] >= 2:  # the first end's slot has been refilled and compared since
                break
            restart = np.flatnonzero(done) if t != 30 else np.array([0])  # step 30: slot 0 restarts mid-episode
            if restart.size:
                obs = obs.copy()
                obs[restart] = refill(restart)
    assert ends[ending] >= 2 and ends[{"cap": "game over", "game over": "cap"}[ending]] == 0, ends


def _play(slots, slot, seed, steps, rng_seed):
    """Start `seed` in `slot` and play it with the obs-dependent policy while the other slots keep going."""
    rng, others = np.random.default_rng(rng_seed), np.random.default_rng(slots.n_slots)
    obs = np.zeros((slots.n_slots,) + slots.obs_shape, np.uint8)
    obs[slot] = slots.reset_slots(np.array([slot]), np.array([seed]))[0]
    record = [obs[slot].copy()]
    for _ in range(steps):
        actions = _actions(others, slots.n_actions, obs)
        actions[slot] = _actions(rng, slots.n_actions, obs[slot:slot + 1])[0]  # its own stream
        obs, rewards, done, frames = slots.step(actions)
        record.append((obs[slot].copy(), rewards[slot], done[slot], frames[slot]))
        for other in np.flatnonzero(done):  # neighbours are refilled at once with fresh seeds
            if other != slot:
                obs = obs.copy()
                obs[other] = slots.reset_slots(np.array([other]), np.array([int(others.integers(2**32))]))[0]
        if done[slot]:
            break
    return record


def _same(a, b):
    assert len(a) == len(b)
    np.testing.assert_array_equal(a[0], b[0])
    for x, y in zip(a[1:], b[1:]):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]


def test_frame_stacks_pushed_by_bytes_equal_the_word_shift():
    """A pixel's 4 frames are one little-endian word, pushed by a shift (`SnapshotSlots._push`); the byte-wise
    push (any other stack or byte order) gives the same observations, and a step hands them over C-contiguous."""
    spec = resolve_env("Breakout")
    with SnapshotSlots(spec, 1, max_frames=2000) as words, SnapshotSlots(spec, 1, max_frames=2000) as by_bytes:
        assert words._words is not None  # this machine is little-endian
        by_bytes._words = None
        a, b = _play(words, 0, 99, 300, rng_seed=3), _play(by_bytes, 0, 99, 300, rng_seed=3)
        _same(a, b)
        assert len(a) > 50 and len({x[0].tobytes() for x in a[1:]}) > 10  # frames that change, not a still screen
        obs, *_ = words.step(np.zeros(1, np.int64))
        assert obs.flags.c_contiguous and obs.shape == (1, 84, 84, 4)


def test_episode_is_independent_of_slot_history_and_neighbours():
    spec, seed = resolve_env("Asterix"), 4242
    with SnapshotSlots(spec, 1, max_frames=20_000) as alone:
        reference = _play(alone, 0, seed, 2000, rng_seed=1)
    assert reference[-1][2]  # it ended by game over
    with SnapshotSlots(spec, 4, max_frames=20_000) as slots:
        slots.reset_slots(np.arange(4), np.array([1, 2, 3, 5]))  # neighbours mid-episode
        for _ in range(17):
            slots.step(np.arange(4) % slots.n_actions)
        _same(_play(slots, 2, seed, 2000, rng_seed=1), reference)  # slot 2 after another episode ran there
        _same(_play(slots, 0, seed, 2000, rng_seed=1), reference)  # later, in another slot


def test_reset_observation_frames_and_idle_slots():
    with SnapshotSlots(resolve_env("Pong"), 3, max_frames=40) as slots:
        obs = slots.reset_slots(np.array([1]), np.array([0]))  # slots 0 and 2 never start
        assert slots.noop_frames[1] == 16 == noop_count(0)  # ale-py's draw for seed 0 (tests/test_envs_atari.py)
        assert obs.shape == (1, 84, 84, 4) and (obs[..., :3] == 0).all() and (obs[..., 3] > 0).any()
        assert slots.active.tolist() == [False, True, False]
        total = 0
        for _ in range(10):
            out, rewards, done, frames = slots.step(np.zeros(3, np.int64))
            assert (frames[[0, 2]] == 0).all() and (rewards[[0, 2]] == 0).all() and not done[[0, 2]].any()
            total += frames[1]
        assert done[1] and total == 40 + 16 and slots.active.tolist() == [False, False, False]
        kept = out.copy()
        _, rewards, done, frames = slots.step(np.zeros(3, np.int64))
        assert not frames.any() and not rewards.any() and not done.any()
        np.testing.assert_array_equal(out, kept)  # a step never overwrites an earlier step's observations


def test_noop_count_is_ale_pys_draw():
    assert [noop_count(s) for s in range(4)] == [16, 12, 13, 16]  # ale-py's values (tests/test_envs_atari.py)
    assert noop_count(2**31 + 1) == noop_count(1) == 12  # ale-py sees seed % 2**31
    # two of the ~1 in 15 million seeds where libstdc++'s Lemire draw (GCC >= 11; the wheel: GCC 14) and
    # the classic divide-and-reject draw disagree (26 and 5): ale-py itself, asked here, says which it is
    rare = np.array([40776050, 45454011 + 2**31], dtype=np.uint64)
    with AtariSlots(resolve_env("Pong"), 2) as ref:
        ref.reset_slots(np.arange(2), rare)
        assert ref.noop_frames.tolist() == [noop_count(int(s)) for s in rare] == [25, 4]
    seeds = np.random.default_rng(7).integers(0, 2**31, 300).tolist()
    assert [noop_count(s) for s in seeds] == [_noop_count_slow(s, 30, 2**32 % 30) for s in seeds]  # numpy MT19937
    counts = np.bincount([noop_count(s) for s in range(3000)], minlength=30)
    assert counts.size == 30 and counts.min() > 50  # uniform on 0..29


def test_make_slots_gives_snapshot_slots_and_bad_inputs_raise():
    slots = make_slots(resolve_env("Pong"), 4, 400)
    assert isinstance(slots, SnapshotSlots) and slots.n_actions == 6 and slots.max_frames == 400
    with pytest.raises(EnvError, match=r"must be in \[0, 5\]"):
        slots.step(np.array([0, 0, 6, 0]))
    with pytest.raises(EnvError, match="shape"):
        slots.step(np.zeros(3, np.int64))
    with pytest.raises(EnvError, match="distinct"):
        slots.reset_slots(np.array([1, 1]), np.array([1, 2]))
    with pytest.raises(EnvError, match=r"\[0, 2\*\*32\)"):
        slots.reset_slots(np.array([1]), np.array([2**32]))
    with pytest.raises(EnvError, match=r"\[0, 3\]"):
        slots.reset_slots(np.array([4]), np.array([1]))
    assert slots.reset_slots(np.array([], np.int64), np.array([], np.int64)).shape == (0, 84, 84, 4)
    slots.close()
    slots.close()
    with pytest.raises(EnvError, match="closed"):
        slots.step(np.zeros(4, np.int64))
