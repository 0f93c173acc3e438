#!/usr/bin/env bash
# MobileNetV2 + TD3 at the paper's budget (section 4.5, Table 8: 7,000 TD3 updates), one seed per call, on the
# CPU: 3,000 random frames, then 7,000 frames with one update each at batch 32 (the paper's batch, 128, is
# 4x the work per update). Resumable like scripts/study.sh: a checkpoint (with the replay buffer) at every
# collector batch of 200 frames, about 25 min of updates; run it again after an interruption and it continues
# from latest.pt (a SIGTERM also saves one at the next safe point). On one torch thread beside one other run an
# update took 5.6-6.3 s (2026-12-16, docs/benchmarks.md), so a run spans several sessions:
#
#   OMP_NUM_THREADS=1 bash scripts/mobilenet.sh 0 &
#
# The run lands in runs/study/mobilenet_paper_budget__<seed>, is flown 100 times on the train and rearranged
# corridors (latest.pt into eval/, best.pt into eval_best/), and `python recipes/report.py` adds it to the study.
# A GPU: add `device=cuda replay_buffer.batch_size=128` through MOBILENET_EXTRA.
set -euo pipefail
cd "$(dirname "$0")/.."
seed=${1:?usage: scripts/mobilenet.sh SEED}
B="collector.total_frames=10000 collector.init_random_frames=3000 optim.utd_ratio=1.0 replay_buffer.batch_size=32"
B="$B checkpoint_every=200 eval.every_frames=1000 eval.final_flights=0 logger.backend=csv"
STUDY_RUNS="mobilenet:$seed" STUDY_TAG=paper_budget STUDY_BEST_LAYOUTS="train rearranged" \
    STUDY_EXTRA="$B ${MOBILENET_EXTRA:-}" bash scripts/study.sh
