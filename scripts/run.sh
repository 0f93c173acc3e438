#!/usr/bin/env bash
# The main job: train the `spread` recipe (stm, the frozen VAE shipped as recipes/vae/spread.pt; the pilot that
# finishes the train corridor) in the fastest configuration measured for one run on a 2-core machine
# (speed=fast: compiled losses, two collector workers, the test corridors flown two at a time), then fly its
# 100 + 100 test flights on the train and rearranged corridors and print the finish share, Eq. 2 and distance of
# each. Two settings that change nothing the pilot learns keep it short: one periodic evaluation, at the end
# (`eval.every_frames`; the recipe's figures read latest.pt), and checkpoints without the replay buffer's dump
# (5 GB at this budget; a run cut short resumes with resume=true and refills its buffer first). Extra arguments
# are Hydra overrides and win over these: `bash scripts/run.sh recipe=paper` trains the paper's method,
# `... preset=quick` a short run, `... replay_buffer.checkpoint=true` keeps the dumps.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
python recipes/train.py recipe=spread speed=fast 'eval.every_frames=${collector.total_frames}' \
  replay_buffer.checkpoint=false "$@"
