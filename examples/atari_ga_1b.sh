#!/usr/bin/env bash
# The paper's Atari GA (SI Table 2): N = 1,000 + 1, T = 20, sigma = 0.002, elite chosen
# from 10 candidates on 30 extra episodes, 20k-frame episodes, 1B game frames.
# Run 5 seeds per game and report the median (paper Sec. 4.1). ~16 h on a 48-core CPU-only desktop.
set -euo pipefail
game=${1:-Frostbite}
seed=${2:-0}
deepga train --preset atari --env "$game" --frames 1e9 --seed "$seed" --out "runs/$game-ga-1b-seed$seed"
# The paper's 6B-frame column continues the same runs:
#   deepga resume "runs/$game-ga-1b-seed$seed" --frames 6e9
