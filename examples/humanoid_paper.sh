#!/usr/bin/env bash
# The paper's Humanoid locomotion experiment (SI "Humanoid locomotion"): Humanoid-v5 (use --env Humanoid-v4 for
# the 376 inputs of the paper's v1), the 2x256 tanh MLP, N = 12,500 + 1, T = 625, fitness = mean of 5 episodes,
# sigma 0.00224 annealed to 0.001 after generation 1,000, normalized-columns init, inputs normalised by statistics
# of 10,000 random policies, 1,500 generations. Each generation plays ~62,500 episodes: a cluster job
# (add --ray ADDRESS), not a laptop one.
set -euo pipefail
deepga train --preset humanoid --seed "${SEED:-0}" --out "${OUT:-runs/humanoid/ga-seed${SEED:-0}}" "$@"
