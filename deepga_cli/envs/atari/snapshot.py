"""Atari episode slots that reset by restoring a snapshot (Such et al. 2018, Sec. 4.1 and SI "frames").

`SnapshotSlots` is `AtariSlots` (deepga_cli/envs/atari/vector.py) without the ROM
reload per episode. `AtariSlots` hands a seeded partial reset to ale-py's C++
vector env, which reloads the ROM (~0.2-0.3 s of CPU: ale-py rebuilds its
phosphor palette in loadROM), resets the game and plays k NOOP frames, k drawn
from std::mt19937(seed). Because the emulator state after that does not
depend on the seed except through k (the ROM load sets up the same machine
for every seed, and with no sticky actions nothing else draws from ALE's
random generator), this module takes, once per game, a snapshot after the
ROM load + reset + k NOOP frames for each k in 0..29, and starts an episode
by restoring snapshot k: ~0.5 ms (half of it the no-op draw) instead of ~0.25 s.

Everything else is a Python transcription of ale-py 0.12.1's
`PreprocessedEnv` (src/ale/vector/preprocessed_env.cpp) for the "deepga-v1"
profile, so that for the same seeds and actions the observations, rewards,
done flags and frames are bit-identical to `AtariSlots`
(tests/test_envs_snapshot.py proves it step by step on eight games):
  - k: libstdc++'s `uniform_int_distribution<int>(0, 29)` on std::mt19937
    (the wheel is built with GCC 14: Lemire's multiply-and-reject draw),
    seeded with ``seed % 2**31`` like ale-py;
  - a step repeats the action for up to 4 frames, stopping after the frame
    that ends the game or reaches the cap; the last two frames are grabbed
    with ALE's grey palette only if the loop gets past the stop test for
    them, max-pooled IN PLACE into the first buffer, then resized to 84x84
    with OpenCV's INTER_AREA (`cv2`, the same call the C++ code makes);
  - the cap counts frames after the reset; the reset observation is three
    zero frames and the restored screen.

Idle slots (never started or ended) are NOT emulated here: they report
reward 0, frames 0 and done False like `AtariSlots`, and their observation
stays the last one they had (zeros before their first episode), where
`AtariSlots`'s C++ env would have auto-reset them. Their observations are
ignored by the contract in both classes.
"""

from __future__ import annotations

import sys
from functools import cache

import numpy as np

from deepga_cli.envs.atari.ale import ALE_SEED_MODULUS, ProfileSlots, load_ale, new_interface, profile_of, rom_path
from deepga_cli.envs.atari.vector import DEFAULT_MAX_FRAMES
from deepga_cli.envs.base import EnvSpec, check_actions, check_int, check_reset_args
from deepga_cli.errors import DependencyMissingError, EnvError

RAW_SHAPE = (210, 160)  # ALE's screen, rows x columns
_U32 = 2**32


def available() -> bool:
    """Whether OpenCV (the resize) can be imported, so that `SnapshotSlots` can be built."""
    import importlib.util

    return importlib.util.find_spec("cv2") is not None


def _cv2():
    """The cv2 module (OpenCV), or a DependencyMissingError naming the package."""
    try:
        import cv2
    except ImportError as e:
        raise DependencyMissingError(
            f"SnapshotSlots resizes frames with OpenCV (import failed: {e});"
            " install it with `pip install opencv-python-headless`"
        ) from None
    return cv2


def noop_count(seed: int, noop_max: int = 30) -> int:
    """The no-op count ale-py draws for an episode seed: uniform_int_distribution(0, noop_max-1)(mt19937(seed % 2**31)).

    libstdc++ >= 11 (ale-py's Linux wheel is built with GCC 14) maps 32-bit
    outputs x to 0..n-1 with Lemire's method: ``x * n >> 32``, drawing again
    while the low half ``(x * n) % 2**32`` is below ``2**32 % n``. The first
    output is computed here directly (~50 us, where building the generator
    takes ~1 ms); a rejected draw (16 in 2**32) goes through numpy's MT19937.
    """
    n = max(noop_max, 1)
    threshold = (_U32 - n) % n
    product = _first_mt19937_output(int(seed) % ALE_SEED_MODULUS) * n
    if product % _U32 >= threshold:
        return product // _U32
    return _noop_count_slow(int(seed) % ALE_SEED_MODULUS, n, threshold)


def _first_mt19937_output(seed: int) -> int:
    """std::mt19937(seed)(): init_genrand up to word 397, the first word of the twist, the tempering."""
    state, mt = seed & 0xFFFFFFFF, [seed & 0xFFFFFFFF]
    for i in range(1, 398):
        state = (1812433253 * (state ^ (state >> 30)) + i) & 0xFFFFFFFF
        mt.append(state)
    y = (mt[0] & 0x80000000) | (mt[1] & 0x7FFFFFFF)
    x = mt[397] ^ (y >> 1) ^ (0x9908B0DF if y & 1 else 0)
    x ^= x >> 11
    x ^= (x << 7) & 0x9D2C5680
    x ^= (x << 15) & 0xEFC60000
    return x ^ (x >> 18)


def _noop_count_slow(seed: int, n: int, threshold: int) -> int:
    """`noop_count` through numpy's MT19937, seeded like std::mt19937 (RandomState(int) uses init_genrand)."""
    key, pos = np.random.RandomState(seed).get_state()[1:3]
    bits = np.random.MT19937()
    bits.state = {"bit_generator": "MT19937", "state": {"key": key, "pos": pos}}
    while True:
        product = int(bits.random_raw()) * n
        if product % _U32 >= threshold:
            return product // _U32


@cache
def _snapshots(game: str, env_id: str, noop_max: int):
    """Per k in 0..noop_max-1: (state, grey screen, ALE episode frame number) after loadROM + reset + k NOOPs."""
    ale_py = load_ale()
    ale = _new_interface(rom_path(game, env_id))
    ale.reset_game()
    out = []
    for _ in range(max(noop_max, 1)):
        out.append((ale.cloneState(include_rng=True), ale.getScreenGrayscale(), int(ale.getEpisodeFrameNumber())))
        ale.act(ale_py.Action.NOOP)  # the C++ no-op loop: act, and reset the game if that ended it
        if ale.game_over():
            ale.reset_game()
    return tuple(out)


def _new_interface(rom: str):
    """An ALEInterface set up as ale-py's vector env sets up each of its envs (no sticky actions)."""
    return new_interface(rom, repeat_action_probability=0.0)


class SnapshotSlots(ProfileSlots):
    """`n_slots` Atari episodes stepped together, reset by snapshot: `AtariSlots`'s API and trajectories.

    Args:
        spec: an Atari `EnvSpec` (from `resolve_env`).
        n_slots: number of episodes played side by side.
        max_frames: episode cap in game frames after the reset.
        num_threads: accepted for `AtariSlots` compatibility; the slots are
            stepped in this one thread (run one process per core instead).

    No slot has an episode until `reset_slots` gives it one. A slot whose
    episode has ended (or never started) is idle: it reports reward 0,
    frames 0 and done False, and is not emulated, until `reset_slots` starts
    its next episode.

    Example:
        >>> slots = SnapshotSlots(resolve_env("Frostbite"), 2, max_frames=400)
        >>> obs = slots.reset_slots(np.array([0, 1]), np.array([7, 8]))  # (2, 84, 84, 4) uint8
        >>> obs, rewards, done, frames = slots.step(np.zeros(2, np.int64))
    """

    def __init__(self, spec: EnvSpec, n_slots: int, max_frames: int = DEFAULT_MAX_FRAMES, num_threads: int = 1):
        if spec.family != "atari":
            raise EnvError(f"SnapshotSlots plays Atari envs; {spec.id!r} is of family {spec.family!r}")
        self.spec, self.env_id = spec, spec.id
        self.profile = p = profile_of(spec)
        if p.fire_reset or p.sticky_actions or p.episodic_life or p.frame_skip < 2 or not p.maxpool:
            raise EnvError(f"SnapshotSlots cannot play profile {spec.profile!r} ({p}); use AtariSlots")
        self.n_slots = check_int("n_slots", n_slots, 1, 4096)
        self.max_frames = check_int("max_frames", max_frames, 1, 2**31 - 1)
        check_int("num_threads", num_threads, 1, 1024)
        self._cv2 = _cv2()
        rom = rom_path(spec.game, spec.id)
        self._snap = _snapshots(spec.game, spec.id, p.noop_max)
        self._ales = [_new_interface(rom) for _ in range(self.n_slots)]  # one emulator per slot
        first = self._ales[0]
        legal = first.getLegalActionSet() if p.full_action_space else first.getMinimalActionSet()
        self._actions = list(legal)
        self.n_actions = len(self._actions)
        self._raw = np.zeros((self.n_slots, 2) + RAW_SHAPE, dtype=np.uint8)  # C++ raw_frames_[0], [1]
        # The frame stacks as the net takes them, (H, W, frames): a step hands them over with no transposing copy
        # (the C++ env keeps (frames, H, W); the values are the same). With 4 frames a pixel's stack is one
        # little-endian uint32 word, oldest frame in its low byte: pushing a frame is a shift and an or.
        self._stack = np.zeros((self.n_slots, p.obs_size, p.obs_size, p.stack_frames), dtype=np.uint8)
        self._words = self._stack.view(np.uint32)[..., 0] if p.stack_frames == 4 and sys.byteorder == "little" else None
        self._newest = np.zeros((p.obs_size, p.obs_size), dtype=np.uint32)  # the pushed frame, in the high byte
        self._elapsed = np.zeros(self.n_slots, dtype=np.int64)  # frames since the reset (the cap's count)
        self._pending = np.zeros(self.n_slots, dtype=np.int64)  # no-op frames not yet reported
        self._active = np.zeros(self.n_slots, dtype=bool)  # slot has an episode in progress
        self.noop_frames = np.zeros(self.n_slots, dtype=np.int64)  # no-op frames of each slot's latest reset

    def _push(self, slot: int) -> None:
        """The C++ process_screen: max the two raw frames into the first, resize it, push it on the stack."""
        raw = self._raw[slot]
        np.maximum(raw[0], raw[1], out=raw[0])
        size = self.profile.obs_size
        frame = self._cv2.resize(raw[0], (size, size), interpolation=self._cv2.INTER_AREA)
        if self._words is not None:  # every pixel's 4 frames move down one byte, the new one goes on top
            words = self._words[slot]
            np.right_shift(words, 8, out=words)
            np.left_shift(frame, 24, out=self._newest, dtype=np.uint32)
            np.bitwise_or(words, self._newest, out=words)
        else:
            stack = self._stack[slot]
            stack[..., :-1] = stack[..., 1:].copy()
            stack[..., -1] = frame

    def reset_slots(self, slots, seeds) -> np.ndarray:
        """Start a new episode in each of `slots` with the matching seed; other slots are untouched.

        Args:
            slots: distinct slot indices, any order.
            seeds: one integer seed in [0, 2**32) per slot (the episode's
                identity: ``seed % 2**31`` fixes the no-op count, as in ale-py).

        Returns:
            uint8 array (len(slots), 84, 84, 4): each new episode's first
            observation, in the order of `slots`.
        """
        self._check_open()
        slots, seeds = check_reset_args(slots, seeds, self.n_slots)
        if slots.size == 0:
            return np.zeros((0,) + self.obs_shape, dtype=np.uint8)
        for slot, seed in zip(slots.tolist(), seeds.tolist()):
            state, screen, noops = self._snap[noop_count(seed, self.profile.noop_max)]
            self._ales[slot].restoreState(state)
            self._raw[slot, 0] = screen  # restoreState does not bring the screen back: it was kept
            self._raw[slot, 1] = 0
            self._stack[slot] = 0
            self._push(slot)
            self._elapsed[slot] = 0
            self._pending[slot] = noops
            self.noop_frames[slot] = noops
            self._active[slot] = True
        return self._stack[slots]

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One agent step in every active slot (idle slots' actions are ignored).

        Args:
            actions: integer array (n_slots,), indices into the minimal action set.

        Returns:
            ``(obs, rewards, done, frames)`` exactly as `AtariSlots.step`: obs
            uint8 (n_slots, 84, 84, 4), a fresh C-contiguous array;
            rewards float64, unclipped; done bool, True on the step that ends
            a slot's episode (game over or cap); frames int64, game frames
            since the previous report, the first step including the reset
            no-ops. Idle slots: 0, False, 0.
        """
        self._check_open()
        actions = check_actions(actions, self.n_slots, self.n_actions, self.spec.id)
        rewards = np.zeros(self.n_slots, dtype=np.float64)
        done = np.zeros(self.n_slots, dtype=bool)
        frames = np.zeros(self.n_slots, dtype=np.int64)
        skip, cap, clip = self.profile.frame_skip, self.max_frames, self.profile.reward_clipping
        for slot in np.flatnonzero(self._active).tolist():
            ale, raw = self._ales[slot], self._raw[slot]
            action = self._actions[actions[slot]]
            elapsed = int(self._elapsed[slot])
            reward = 0
            over = False
            for skip_id in range(skip, 0, -1):  # the C++ loop, frame by frame
                reward += ale.act(action)
                over = ale.game_over()
                elapsed += 1
                if over or elapsed >= cap:
                    break  # the stopping frame is not grabbed: the buffers keep older frames
                if skip_id <= 2:
                    ale.getScreenGrayscale(raw[skip_id - 1])
            self._push(slot)
            frames[slot] = elapsed - self._elapsed[slot] + self._pending[slot]
            self._pending[slot] = 0
            self._elapsed[slot] = elapsed
            rewards[slot] = min(max(reward, -1), 1) if clip else reward
            done[slot] = over or elapsed >= cap
        self._active &= ~done
        return self._stack.copy(), rewards, done, frames

    renders = True

    def render(self, slot: int) -> np.ndarray:
        """The slot's screen at full resolution: ALE's `getScreenRGB`, uint8 (210, 160, 3), a fresh array.

        After a `step` it is the last frame that step emulated (the one that
        ended the episode, if it ended). Right after `reset_slots` it is NOT
        the episode's first screen: restoring a snapshot does not bring the
        screen back, so a recorder takes one frame per step.
        """
        self._check_open()
        slot = check_int("slot", slot, 0, self.n_slots - 1)
        return self._ales[slot].getScreenRGB()

    def _release(self) -> None:
        """Drop the emulators."""
        self._ales = []
