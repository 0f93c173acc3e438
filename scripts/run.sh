#!/usr/bin/env bash
# The main job: train the `spread` recipe (stm, the frozen VAE shipped as recipes/vae/spread.pt; the pilot that
# finishes the train corridor) in the fastest configuration measured for one run on a 2-core machine
# (speed=fast: compiled losses, two collector workers), then fly its 100 + 100 test flights on the train and
# rearranged corridors and print the finish share, Eq. 2 and distance of each. Extra arguments are Hydra
# overrides: `bash scripts/run.sh recipe=paper` trains the paper's method, `... preset=quick` a short run.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
python recipes/train.py recipe=spread speed=fast "$@"
