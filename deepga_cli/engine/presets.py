"""Named starting configurations: the paper's experiments and a laptop-sized quickstart."""

from __future__ import annotations

from deepga_cli.engine.config import TrainConfig

PRESETS = {
    # SI Table 2, Atari column: N = 1,000 + 1, T = 20, sigma = 0.002, 1B game frames.
    "atari": TrainConfig(),
    # A real Atari run that learns within minutes on 2 cores: a small population,
    # episodes cut at 4,000 game frames, a short table (a prefix of the paper's).
    "quickstart": TrainConfig(
        env="Frostbite",
        arch="nature-dqn",
        population=24,
        truncation=6,
        sigma=0.002,
        elite_candidates=4,
        elite_episodes=3,
        frames=400_000,
        max_episode_frames=4_000,
        noise_length=32_000_000,
    ),
}

# Test episodes `deepga train` plays with the best elite at the end (the paper: 200 via `deepga eval`).
TEST_EPISODES = {"atari": 0, "quickstart": 8}
