"""Hard Maze: Gymnasium contract, the reference dynamics on hand-computed cases, sensors, images, slots, errors.

Trajectories are compared exactly, step by step; the maze draws nothing at
random, so a fixed action table makes every episode reproducible.
"""

import json
import math
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from deepga_cli.envs import maze
from deepga_cli.envs.maze import route as maze_route
from deepga_cli.envs.maze import (
    ANG_VEL, GOAL, HEADING, SPEED, START, WALLS, X, Y, HardMazeEnv, ImageHardMazeEnv, MazeSlots,
    env_info, goal_distance, make_slots, move, rangefinders, sensors, start_state, wall_distance,
)
from deepga_cli.envs.registry import FAMILIES, EnvSpec
from deepga_cli.errors import ConfigError, EnvError

REFERENCE = Path(__file__).parent / "data" / "hard_maze.json"  # the original maze file's numbers (tests/data/README.md)
D0 = math.hypot(START[0] - GOAL[0], START[1] - GOAL[1])  # sqrt(26921) = 164.076...
GAMES = ["hard-maze", "image-hard-maze"]
GYM_IDS = {short: FAMILIES["maze"].env_id(short) for short in FAMILIES["maze"].names()}
ENVS = {"hard-maze": HardMazeEnv, "image-hard-maze": ImageHardMazeEnv}


def _actions(seed: int, steps: int = 400) -> np.ndarray:
    """A fixed action table that drives around and bumps walls (some entries beyond [-0.5, 0.5])."""
    return np.random.default_rng(seed).uniform(-0.7, 0.7, size=(steps, 2)).astype(np.float32)


def _one(state, actions):
    """`move` on one robot: (5,) state, (2,) action."""
    return move(np.asarray(state, np.float64)[None], np.asarray(actions, np.float64)[None])[0]


@pytest.mark.parametrize("env_id", list(GYM_IDS.values()))
def test_check_env_passes_without_warnings(env_id):
    env = gymnasium.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_registration_is_idempotent():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        maze.gym_env.register()
    assert all(env_id in gymnasium.registry for env_id in GYM_IDS.values())


def test_gymnasium_registers_exactly_the_ids_of_deepgas_registry_entry():
    """One registration, read from the maze's registry entry: every id deepga records is Gymnasium's, and back."""
    registered = {k: v for k, v in gymnasium.registry.items() if v.entry_point.__class__ is str
                  and v.entry_point.startswith("deepga_cli.envs.maze")}
    assert set(registered) == set(GYM_IDS.values()) == {"deepga/HardMaze-v0", "deepga/ImageHardMaze-v0"}
    for short, env_id in GYM_IDS.items():
        assert registered[env_id].entry_point == f"deepga_cli.envs.maze.gym_env:{short}Env"
        assert gymnasium.make(f"deepga_cli.envs.maze:{env_id}").unwrapped.__class__.__name__ == f"{short}Env"


def test_geometry_matches_the_reference():
    ref = json.loads(REFERENCE.read_text())  # shipped with the tests: a missing file fails, never skips
    geo = maze.geometry()
    np.testing.assert_array_equal(WALLS, np.array(ref["walls"], dtype=np.float64))
    assert geo.start == tuple(ref["start"]) and geo.goal == tuple(ref["goal"])
    assert geo.start_heading == ref["start_heading_degrees"] and geo.robot_radius == ref["robot_radius"]
    assert geo.goal_radius == ref["goal_reached_radius"] and maze.EPISODE_STEPS == ref["episode_steps"]
    assert geo.extent == (tuple(ref["extent"]["x"]), tuple(ref["extent"]["y"]))
    assert wall_distance(np.array([START[0]]), np.array([START[1]]))[0] >= maze.ROBOT_RADIUS


def test_accelerates_at_most_0_2_per_step_and_moves_before_turning():
    s1 = _one(start_state(1)[0], [0.5, 0.5])  # o = 1: targets 3 deg/step and 3 units/step
    assert (s1[ANG_VEL], s1[SPEED], s1[HEADING]) == (0.2, 0.2, 0.2)
    assert (s1[X], s1[Y]) == (START[0] + 0.2, START[1])  # the move used heading 0, not 0.2
    s2 = _one(s1, [0.5, 0.5])
    assert s2[SPEED] == pytest.approx(0.4) and s2[HEADING] == pytest.approx(0.6)  # 0.2 + 0.4
    assert s2[X] == s1[X] + s2[SPEED] * math.cos(math.radians(0.2))
    assert s2[Y] == s1[Y] + s2[SPEED] * math.sin(math.radians(0.2))
    state, speeds = start_state(1)[0], []
    for _ in range(20):
        state = _one(state, [1e6, 1e6])  # beyond the box: clipped like 0.5
        speeds.append(state[SPEED])
    np.testing.assert_allclose(speeds[:15], 0.2 * np.arange(1, 16))
    assert speeds[14:] == [3.0] * 6 and state[ANG_VEL] == 3.0


def test_a_target_within_reach_is_taken_exactly():
    a = np.array([0.05, -0.02])
    state = _one(start_state(1)[0], a)
    target = (np.clip(a + 0.5, 0, 1) - 0.5) * 6  # 0.3 deg/step (beyond reach), -0.12 units/step (within)
    assert state[ANG_VEL] == 0.2 and state[SPEED] == target[1]


def test_no_move_into_a_wall_but_the_turn_applies():
    state = np.array([36.0, 190.0, 90.0, 3.0, 0.0])  # facing down at full speed; the bottom wall is at y ~ 201.4
    s1 = _one(state, [0.5, 0.5])
    assert (s1[X], s1[Y], s1[HEADING]) == (36.0, 193.0, 90.2)  # clearance 8.38: allowed
    s2 = _one(s1, [0.5, 0.5])  # the candidate y ~ 196 is 5.4 from the wall
    assert (s2[X], s2[Y]) == (s1[X], s1[Y]) and s2[HEADING] == pytest.approx(90.6) and s2[SPEED] == 3.0


def test_heading_wraps_into_0_360():
    s = _one(start_state(1)[0], [-0.5, 0.0])  # turn -0.2 from heading 0
    assert s[HEADING] == pytest.approx(359.8) and 0 <= s[HEADING] < 360
    s = _one([100.0, 120.0, 359.9, 0.0, 0.2], [0.5, 0.0])  # turn 0.2 + 0.2
    assert s[HEADING] == pytest.approx(0.3) and 0 <= s[HEADING] < 360
    s = _one([100.0, 120.0, 1e-17, 0.0, 0.0], [-1e-16, 0.0])  # heading -6.6e-16: mod 360 rounds to 360.0
    assert s[ANG_VEL] < 0 and s[HEADING] == 0.0


def test_doing_nothing_scores_minus_the_start_distance():
    env = HardMazeEnv()
    obs, info = env.reset(seed=3)
    rewards = []
    for t in range(400):
        obs, r, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        rewards.append(r)
        assert terminated == (t == 399) and not truncated
    assert sum(rewards) == -D0 == rewards[-1] and rewards[:-1] == [0.0] * 399
    assert (info["x"], info["y"], info["distance"]) == (START[0], START[1], D0)
    with pytest.raises(EnvError, match="after the episode ended"):
        env.step(np.zeros(2, np.float32))


def test_per_step_returns_sum_to_the_distance_gained():
    env = HardMazeEnv(reward_mode="per-step")
    env.reset()
    total = 0.0
    for a in _actions(5):
        _, r, terminated, _, info = env.step(a)
        total += r
    assert terminated and info["distance"] != D0
    assert total == pytest.approx(D0 - info["distance"], abs=1e-9)


def test_max_frames_caps_the_episode_and_pays_the_final_distance():
    env = HardMazeEnv(max_frames=10)
    env.reset()
    for t, a in enumerate(_actions(1, 10)):
        _, r, terminated, truncated, info = env.step(a)
    assert truncated and not terminated and r == -info["distance"]


@pytest.mark.parametrize("game", GAMES)
def test_deterministic_whatever_the_seed(game):
    runs = []
    for seed in (1, 2):
        env = ENVS[game]()
        obs, _ = env.reset(seed=seed)
        trace = [obs]
        for a in _actions(9, 120):
            obs, r, _, _, info = env.step(a)
            trace += [obs, np.array([r, info["x"], info["y"]])]
        runs.append(trace)
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("game", GAMES)
def test_a_slot_replays_the_env_bit_for_bit(game):
    """Slot 2 plays the Env's episode while the other slots play other actions and are refilled mid-way."""
    n, ref = 5, _actions(11)
    env = ENVS[game](reward_mode="per-step")
    slots = MazeSlots(game, n, reward_mode="per-step")
    obs_env, _ = env.reset(seed=0)
    slots.reset_slots(np.array([0, 1]), np.array([5, 6]))
    rng = np.random.default_rng(0)
    started = False
    for t in range(430):
        if t == 30:
            obs = slots.reset_slots(np.array([4, 2]), np.array([1, 2]))
            np.testing.assert_array_equal(obs[1], obs_env)
            started = True
        if t in (100, 250):
            slots.reset_slots(np.array([0, 3]), np.array([t, t + 1]))  # slot 0 mid-episode, slot 3 idle
        actions = rng.uniform(-1, 1, size=(n, 2)).astype(np.float32)
        if started and t - 30 < 400:
            actions[2] = ref[t - 30]
            obs_env, r, terminated, _, info = env.step(ref[t - 30])
        obs, rewards, done, frames = slots.step(actions)
        if started and t - 30 < 400:
            np.testing.assert_array_equal(obs[2], obs_env)
            assert rewards[2] == r and done[2] == terminated and frames[2] == 1
            assert tuple(slots.behaviors(np.array([2]))[0]) == (info["x"], info["y"])
    assert not slots.active[2] and slots.behaviors(np.array([2]))[0].tolist() == [info["x"], info["y"]]


def test_idle_slots_report_nothing_and_keep_their_observation():
    slots = MazeSlots("hard-maze", 3, max_frames=2)
    first = slots.reset_slots(np.array([1]), np.array([0]))
    for t in range(3):
        obs, rewards, done, frames = slots.step(np.full((3, 2), 0.5, np.float32))
        assert rewards[[0, 2]].tolist() == [0, 0] and frames[[0, 2]].tolist() == [0, 0] and not done[[0, 2]].any()
        np.testing.assert_array_equal(obs[0], 0)
    assert done.tolist() == [False, False, False] and frames.tolist() == [0, 0, 0]  # slot 1 ended at step 2
    assert not np.array_equal(obs[1], first[0]) and not slots.active.any()


def _ray(x, y, heading, angle):
    """Reference rangefinder: solve each ray-wall 2x2 system with numpy.linalg."""
    rad = math.radians(heading + angle)
    d = np.array([100 * math.cos(rad), 100 * math.sin(rad)])
    best = 1.0
    for a, b in WALLS:
        m = np.column_stack([d, a - b])  # p + t d = a + u (b - a)
        if abs(np.linalg.det(m)) < 1e-12:
            continue
        t, u = np.linalg.solve(m, a - np.array([x, y]))
        if 0 <= t <= 1 and 0 <= u <= 1:
            best = min(best, t)
    return best


def test_sensors_at_the_start_by_hand():
    obs = sensors(start_state(1))[0]
    assert obs.dtype == np.float32 and obs.shape == (11,)
    hand = [
        1.0,  # -90 (up the picture): nothing within 100
        _ray(*START, 0, -45),  # up-right: the long diagonal wall (57,106)-(158,162), ~0.816
        (77 + 31 * 17 / 37 - 36) / 100,  # 0: the wall (77,201)-(108,164) crosses y = 184 at x = 77 + 31 * 17/37
        _ray(*START, 0, 45),  # down-right: the bottom wall
        (202 - 4 * 29 / 188 - 184) / 100,  # 90 (down): the bottom wall at x = 36
        (36 - (4 + 3 * 135 / 153)) / 100,  # 180: the left wall at y = 184
    ]
    np.testing.assert_allclose(obs[1:7], hand, rtol=1e-6)
    assert obs[0] == 1.0 and obs[7:].tolist() == [0, 0, 0, 1]  # the goal is straight up: bearing 268.3, slice [225, 315)


def test_rangefinders_and_radar_against_a_reference():
    rng = np.random.default_rng(4)
    state = start_state(40)
    state[:, X], state[:, Y], state[:, HEADING] = rng.uniform(10, 190, 40), rng.uniform(10, 200, 40), rng.uniform(0, 360, 40)
    got = rangefinders(state)
    for i, (x, y, h) in enumerate(state[:, :3]):
        want = [_ray(x, y, h, a) for a in maze.RANGEFINDER_ANGLES]
        np.testing.assert_allclose(got[i], want, rtol=1e-9, atol=1e-12)
        bearing = (math.degrees(math.atan2(GOAL[1] - y, GOAL[0] - x)) - h) % 360
        assert sensors(state[i:i + 1])[0, 7 + int(((bearing + 45) % 360) // 90)] == 1.0


def test_image_observation_layout():
    env = ImageHardMazeEnv()
    obs, _ = env.reset()
    assert obs.shape == (84, 84, 4) and obs.dtype == np.uint8
    assert not obs[..., :3].any() and set(np.unique(obs[..., 3]).tolist()) == {0, 128, 200, 255}
    rows, cols = np.nonzero(obs[..., 3] == 200)
    assert (cols.mean() + 0.5, rows.mean() + 0.5) == pytest.approx((2 + 0.4 * START[0], 0.4 * START[1]), abs=0.3)
    frames = [obs[..., 3]]
    for _ in range(4):
        new, *_ = env.step(np.array([0.5, 0.5], np.float32))
        np.testing.assert_array_equal(new[..., :3], obs[..., 1:])  # the stack shifts toward channel 0
        obs = new
        frames.append(obs[..., 3])
    np.testing.assert_array_equal(obs, np.stack(frames[1:], axis=-1))
    assert not np.array_equal(frames[0], frames[4])  # the robot moved


def test_image_slots_stack_each_slots_own_frames():
    # Many slots, some idle and some reset mid-way in a shuffled order: every slot's observation must be the
    # maze with the robot drawn at that slot's last 4 positions (zeros before its first frame).
    from deepga_cli.envs.maze.render import ROBOT_VALUE, ObsPainter

    painter, n = ObsPainter(), 5
    slots = MazeSlots("image-hard-maze", n)
    rng = np.random.default_rng(8)
    history = {s: [] for s in range(n)}  # slot -> frames since its latest reset

    def check(obs):
        for s in np.flatnonzero(slots.active):
            want = np.zeros((84, 84, 4), np.uint8)
            last = history[s][-4:]
            want[..., 4 - len(last):] = np.stack(last, axis=-1)
            np.testing.assert_array_equal(obs[s], want)

    def frame(s):  # the maze, then slot s's robot disk over it
        x, y = slots.state[s, :2]
        _, rows, cols = painter.robot_pixels(np.array([x]), np.array([y]))
        out = painter.static.copy()
        out[rows, cols] = ROBOT_VALUE
        return out

    first = slots.reset_slots(np.array([3, 0, 1]), np.array([0, 0, 0]))  # slots 2 and 4 idle
    for s in (3, 0, 1):
        history[s] = [frame(s)]
    np.testing.assert_array_equal(first[0], np.concatenate([np.zeros((84, 84, 3), np.uint8), history[3][0][..., None]], -1))
    for t in range(12):
        obs, *_ = slots.step(rng.uniform(-1, 1, (n, 2)))
        for s in np.flatnonzero(slots.active):
            history[s].append(frame(s))
        check(obs)
        if t == 5:
            slots.reset_slots(np.array([4, 1, 2]), np.array([0, 0, 0]))  # a restart among fresh ones, shuffled
            for s in (4, 1, 2):
                history[s] = [frame(s)]
        if t == 9:
            order = np.array([2, 0, 4, 1, 3])  # every slot, not in order
            got = slots.reset_slots(order, np.zeros(n, np.int64))
            for s in order:
                history[s] = [frame(s)]
            check(dict(zip(order.tolist(), got)))
    assert slots.active.all()


def test_image_observations_equal_the_background_outside_the_foreground():
    # Slots reset at different times, some idle, some restarted in a shuffled order: outside their foreground
    # rectangles the observations are the bare maze exactly, and the rectangles are tight (each drawn frame's
    # rectangle is its robot disk's bounding box: the frame differs from the background in its first and last
    # rows and columns).
    n = 5
    slots = MazeSlots("image-hard-maze", n)
    rng = np.random.default_rng(3)
    background = slots.background
    assert background.shape == (84, 84, 4) and not background.flags.writeable

    def check(idx, obs):
        i, top, left, bottom, right = slots.foreground(idx)
        assert (np.diff(i) >= 0).all() and (top < bottom).all() and (left < right).all()
        listed = np.zeros((len(idx), 84, 84), bool)
        for j, t, lf, b, r in zip(i, top, left, bottom, right):
            listed[j, t:b, lf:r] = True
        np.testing.assert_array_equal(obs[~listed], np.broadcast_to(background, obs.shape)[~listed])
        for j in range(len(idx)):
            mine = (i == j) & (bottom - top <= 8)  # the robot's disks (the maze's rectangle is larger)
            assert 1 <= mine.sum() <= 4
            differs = (obs[j] != background).any(axis=2)
            for t, lf, b, r in zip(top[mine], left[mine], bottom[mine], right[mine]):
                box = differs[t:b, lf:r]
                assert box[0].any() and box[-1].any() and box[:, 0].any() and box[:, -1].any()

    obs = slots.reset_slots(np.array([3, 0]), np.array([0, 0]))
    check(np.array([3, 0]), obs)
    for t in range(10):
        obs, *_ = slots.step(rng.uniform(-1, 1, (n, 2)))
        live = np.flatnonzero(slots.active)
        check(live, obs[live])
        if t in (2, 6):
            order = np.array([4, 0, 2]) if t == 2 else np.array([1, 3, 0, 2, 4])
            check(order, slots.reset_slots(order, np.zeros(order.size, np.int64)))
    with pytest.raises(EnvError, match="no foreground"):
        MazeSlots("hard-maze", 1).foreground([0])


def test_render_and_geometry():
    env = ImageHardMazeEnv(render_mode="rgb_array", render_scale=2)
    env.reset()
    picture = env.render()
    assert picture.shape == (420, 400, 3) and picture.dtype == np.uint8
    assert HardMazeEnv().render() is None


def test_slot_api_through_an_env_spec():
    for name, game in maze.GAMES.items():
        spec = EnvSpec(GYM_IDS[name], "maze", game, "final-distance")
        info = env_info(spec)
        slots = make_slots(spec, 4, 400, 1)
        assert (info.obs_shape, info.obs_dtype, info.n_outputs, info.output) == (
            slots.obs_shape, str(slots.obs_dtype), 2, "continuous")
        assert slots.bc_dim == 2 and slots.n_actions == 2
        obs = slots.reset_slots(np.array([3, 0]), np.array([1, 2]))
        assert obs.shape == (2,) + slots.obs_shape and slots.active.tolist() == [True, False, False, True]
        assert slots.behaviors(np.array([3])).tolist() == [list(START)]


def test_errors_are_one_line():
    slots = MazeSlots("hard-maze", 2)
    slots.reset_slots(np.array([0]), np.array([0]))
    bad = [
        lambda: slots.step(np.zeros(2, np.float32)),  # shape
        lambda: slots.step(np.full((2, 2), np.nan)),  # NaN in a live slot
        lambda: slots.reset_slots(np.array([2]), np.array([0])),  # slot out of range
        lambda: slots.reset_slots(np.array([0]), np.array([-1])),  # seed out of range
        lambda: slots.behaviors(np.array([5])),
        lambda: HardMazeEnv().step(np.zeros(2)),  # before reset
        lambda: make_slots(EnvSpec("deepga/HardMaze-v0", "maze", "hard-maze", "final-distance"), 0, 400, 1),
    ]
    for call in bad:
        with pytest.raises(EnvError) as e:
            call()
        assert "\n" not in str(e.value)
    env = HardMazeEnv()
    env.reset()
    with pytest.raises(EnvError, match=r"shape \(2,\)"):
        env.step(np.zeros(3))
    with pytest.raises(ConfigError, match="per-step"):
        MazeSlots("hard-maze", 1, reward_mode="final")
    with pytest.raises(ConfigError, match="final-distance"):
        env_info(EnvSpec("deepga/HardMaze-v0", "maze", "hard-maze", "deepga-v1"))
    slots.step(np.array([[0, 0], [np.nan, 0]]))  # the idle slot's NaN is ignored
    slots.close()
    with pytest.raises(EnvError, match="closed"):
        slots.step(np.zeros((2, 2)))


def test_goal_distance_and_start():
    assert goal_distance(start_state(2)).tolist() == [D0, D0]


def test_region_follows_the_one_way_round_not_the_crow_flight():
    # Trap 2 lies 39 from the goal as the crow flies but on the first stretch of the way; the top corridor,
    # far from the goal on the right, is the fourth of five stretches.
    points = {
        maze.START: 0, (28.0, 59.0): 0,  # the start and Trap 2, west of the centre wall
        (150.0, 190.0): 1,  # the bottom right
        (120.0, 130.0): 2,  # between the two long diagonals
        (100.0, 70.0): 3,  # north of the middle corridor, under the slanted wall
        (100.0, 20.0): 4, (170.0, 15.0): 4, (20.0, 30.0): 4,  # the top corridor and the goal's room
        maze.GOAL: 5, (31.0, 25.0): 5,
    }
    xs, ys = np.array(list(points)).T
    assert maze_route.region(xs, ys).tolist() == list(points.values())
    assert len(maze_route.REGIONS) == 6 and maze_route.REGIONS[5] == "goal"
