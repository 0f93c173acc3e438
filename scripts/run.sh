#!/usr/bin/env bash
# The main job: train the default stm model (TD3 + VAE) on the train layout and evaluate it on 100
# test flights. Extra arguments are Hydra overrides, e.g. `bash scripts/run.sh preset=quick`.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
python recipes/train.py "$@"
