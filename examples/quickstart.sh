#!/usr/bin/env bash
# The README's main job: a real GA run on Frostbite that learns within minutes on 2 cores
# (N = 24, T = 6, nature-dqn net, 4k-frame episodes, 400k game frames), then a test score.
set -euo pipefail
deepga train --preset quickstart --out runs/quickstart --force
deepga info runs/quickstart/best.dga
deepga decode runs/quickstart/best.dga -o runs/quickstart/best.h5
