#!/usr/bin/env bash
# MobileNetV2 + TD3 at the paper's budget (section 4.5, Table 8: 7,000 TD3 updates), one seed per call, on the
# CPU: 3,000 random frames, then 7,000 frames with one update each at batch 32 (the paper's batch, 128, is
# 4x the work per update). Resumable like scripts/study.sh: a checkpoint (with the replay buffer) at every
# collector batch of 200 frames, about 25 min of updates; run it again after an interruption and it continues
# from latest.pt (a SIGTERM also saves one at the next safe point). On one torch thread beside one other run an
# update took 5.6-6.3 s (2026-12-16, docs/benchmarks.md), so a run spans several sessions:
#
#   OMP_NUM_THREADS=1 bash scripts/mobilenet.sh 0 &              # the paper's 7,000 updates
#   OMP_NUM_THREADS=1 bash scripts/mobilenet.sh 0 equal_time &   # the default stm run's compute
#
# The run lands in runs/study/mobilenet_<budget>__<seed>, is flown 100 times on the train and rearranged
# corridors (latest.pt into eval/, best.pt into eval_best/), and `python recipes/report.py` adds it to the study.
# A GPU: add `device=cuda replay_buffer.batch_size=128` through MOBILENET_EXTRA.
set -euo pipefail
cd "$(dirname "$0")/.."
seed=${1:?usage: scripts/mobilenet.sh SEED [paper_budget|equal_time]}
budget=${2:-paper_budget}
case $budget in
    # 3,000 random frames, then 7,000 frames with one update each
    paper_budget)
        frames=10000 utd=1.0 every=1000 best="train rearranged" ;;
    # equal compute to the default stm run (24.6 min of training, docs/training.md): 3,000 random frames, then
    # 342 updates (two collector batches at 0.855 updates per frame: the batch that completes the random frames
    # earns its updates, 2,800-3,000, and 3,000-3,200), what 24.6 min buy at the 4.14 s per update and 44 ms
    # per collected frame that `bench train --model mobilenet --batch-size 32` measured on the quiet 2-core
    # machine (2 torch threads, 2026-12-16, docs/benchmarks.md); no periodic evaluation (it would fall in the
    # random frames), so no best.pt
    equal_time) frames=3200 utd=0.855 every=1000000 best="" ;;
    *) echo "scripts/mobilenet.sh: the budget must be paper_budget or equal_time, got '$budget'" >&2; exit 2 ;;
esac
B="collector.total_frames=$frames collector.init_random_frames=3000 optim.utd_ratio=$utd replay_buffer.batch_size=32"
B="$B checkpoint_every=200 eval.every_frames=$every eval.final_flights=0 logger.backend=csv"
STUDY_RUNS="mobilenet:$seed" STUDY_TAG=$budget STUDY_BEST_LAYOUTS=$best \
    STUDY_EXTRA="$B ${MOBILENET_EXTRA:-}" bash scripts/study.sh
