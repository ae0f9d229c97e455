#!/usr/bin/env bash
# The paper's Image Hard Maze (SI Table 2): GA-NS with N = 20,000 + 1, T = 61, sigma = 0.005, archive p = 0.01,
# the 4M-parameter conv net on 84x84x4 images, 400-step episodes, 10 runs per algorithm; then the GA for contrast.
# One generation is 8M steps of a 4M net: a cluster job (add --ray ADDRESS).
set -euo pipefail
for seed in $(seq 0 9); do
  deepga train --preset image-hard-maze --algo ns --seed "$seed" --out "runs/image-hard-maze/ns-seed$seed" "$@"
  deepga train --preset image-hard-maze --algo ga --seed "$seed" --out "runs/image-hard-maze/ga-seed$seed" "$@"
done
deepga report runs/image-hard-maze/* --markdown
