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
    # SI Table 2, Image Hard Maze column: GA-NS, N = 20,000 + 1, T = 61, sigma = 0.005, archive p = 0.01,
    # the 4M conv net on 84x84x4 images; deterministic, so one episode and no elite re-evaluation.
    # 1.6e9 frames is about 200 generations of 20,000 x 400 steps.
    "image-hard-maze": TrainConfig(
        env="ImageHardMaze", algo="ns", arch="atari-large", population=20_000, truncation=61, sigma=0.005,
        elite_candidates=1, elite_episodes=0, frames=1_600_000_000, max_episode_frames=400, archive_p=0.01,
    ),
    # The classic sensor Hard Maze (11 inputs) with a 2 x 32 tanh MLP: the same search in seconds.
    # 250 generations of 100 x 400 steps: GA-NS found the goal at generation 225 of a first trial run.
    "hard-maze": TrainConfig(
        env="HardMaze", algo="ns", arch="mlp-small", population=100, truncation=10, sigma=0.05,
        elite_candidates=1, elite_episodes=0, frames=100 * 400 * 250, max_episode_frames=400,
        noise_length=4_000_000,
    ),
    # The Image Hard Maze at a 2-core scale: the same 84x84x4 images and 400-step episodes, GA-NS with the
    # 27,754-parameter conv-tiny net, N = 250 + 1, T = 25, sigma = 0.05, k = 25; 400 generations of 250 x 400
    # steps (40M frames), ~27 minutes per run with GA-NS and the GA side by side on 2 cores (--slots 128), the
    # background forward (policies/sparse.py) making it as fast as N = 100 was before. README: GA-NS reached
    # the goal (seed 3, generation 285); with N = 100 + 1, T = 10 no seed of 5 did.
    "image-hard-maze-small": TrainConfig(
        env="ImageHardMaze", algo="ns", arch="conv-tiny", population=250, truncation=25, sigma=0.05,
        elite_candidates=1, elite_episodes=0, frames=10**12, generations=400, max_episode_frames=400,
        noise_length=4_000_000,
    ),
    # SI "Humanoid locomotion": N = 12,500 + 1, T = 625, sigma 0.00224 annealed to 0.001 after
    # 1,000 generations, fitness the mean of 5 episodes, normalized-columns init, inputs normalised by
    # statistics of 10,000 random policies; no elite re-evaluation (the paper used none here).
    "humanoid": TrainConfig(
        env="Humanoid", algo="ga", arch="mlp", init="normc", population=12_500, truncation=625, sigma=0.00224,
        sigma_schedule=((1001, 0.001),), episodes=5, elite_candidates=1, elite_episodes=0,
        frames=10**12, generations=1500, max_episode_frames=1000, obs_norm_policies=10_000,
    ),
}

# Test episodes `deepga train` plays with the best elite at the end (the paper: 200 via `deepga eval`).
TEST_EPISODES = {"atari": 0, "quickstart": 8, "hard-maze": 1, "image-hard-maze-small": 1}
