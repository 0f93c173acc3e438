#!/usr/bin/env bash
# The reproduction study's runs, one after another, each resumable: stop it at any point and start it
# again; a finished run (result.json present) is skipped, an interrupted one resumes from latest.pt.
# Then every finished run is flown 100 times on the train and the rearranged layout.
#
#   bash scripts/study.sh                       # the runs listed below
#   STUDY_EVAL=0 bash scripts/study.sh         # train only
#   STUDY_RUNS="stm:0 single:1" bash scripts/study.sh
#   STUDY_EXTRA="collector.exploration=ou collector.exploration_scale=0.3" STUDY_TAG=ou bash scripts/study.sh
#   # randomised corridors (then recipes/evaluate.py --layout random --layout-seed 1001..1003 per run):
#   STUDY_RUNS="stm:0 stm:1 stm:2" STUDY_TAG=random STUDY_EXTRA="env.layout=random collector.total_frames=24000" bash scripts/study.sh
#   # mobilenet at the budget a CPU fits (docs/results.md), and stm at the same budget for comparison:
#   B="collector.total_frames=4000 optim.utd_ratio=0.125 replay_buffer.batch_size=32 eval.every_frames=1000000 eval.final_flights=0"
#   STUDY_RUNS="mobilenet:0 mobilenet:1 mobilenet:2" STUDY_EXTRA="$B" bash scripts/study.sh
#   STUDY_RUNS="stm:0 stm:1 stm:2" STUDY_TAG=mobilenet_budget STUDY_EXTRA="$B" bash scripts/study.sh
#
#   # also fly best.pt (the checkpoint chosen on the periodic evaluation, seeds 10000+) into eval_best/; a best.pt
#   # that holds latest.pt's pilot (agent_io.same_policy) gets a copy of latest.pt's flights instead:
#   STUDY_BEST_LAYOUTS="train rearranged" bash scripts/study.sh
#
# Runs land in runs/study/<model><tag>__<seed> (STUDY_DIR=... another folder); evaluations in runs/study/<...>/eval/ (best.pt: eval_best/). `python recipes/report.py`
# copies the small artifacts to results/study/ and writes docs/results.md.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/_best_flights.sh
source scripts/_venv.sh

RUNS=${STUDY_RUNS:-"single:0 continuous:0 stm:1 stm:2 single:1 continuous:1 single:2 continuous:2"}
TAG=${STUDY_TAG:-}
EXTRA=${STUDY_EXTRA:-}
FLIGHTS=${STUDY_FLIGHTS:-100}

for run in $RUNS; do
    model=${run%%:*}
    seed=${run##*:}
    dir="${STUDY_DIR:-runs/study}/${model}${TAG:+_$TAG}__${seed}"
    if [[ ! -f "$dir/result.json" ]]; then
        echo "== train $dir"
        # resume=true continues latest.pt when there is one, and starts from scratch when there is not
        # shellcheck disable=SC2086
        python recipes/train.py model="$model" seed="$seed" output_dir="$dir" resume=true progress=false $EXTRA \
            || { echo "!! $dir did not finish"; continue; }
        # an interrupted run (SIGINT/SIGTERM: checkpoint saved) writes no result.json; the same command resumes it
        [[ -f "$dir/result.json" ]] || { echo "!! $dir was stopped before its end"; continue; }
    fi
    # a finished run's replay buffer dump (up to a few GB) serves only to extend it: the study does not keep it
    [[ -f "$dir/result.json" ]] && rm -rf "$dir"/replay_buffer-*
    [[ ${STUDY_EVAL:-1} == 1 ]] || continue
    for layout in train rearranged; do
        if [[ ! -f "$dir/eval/$layout.csv" ]]; then
            echo "== evaluate $dir on $layout"
            python recipes/evaluate.py "$dir/latest.pt" --layout "$layout" --flights "$FLIGHTS" --out "$dir/eval" \
                || echo "!! evaluation of $dir on $layout failed"
        fi
    done
    same=0
    if [[ -n ${STUDY_BEST_LAYOUTS:-} ]] && same_pilot "$dir"; then same=1; fi
    for layout in ${STUDY_BEST_LAYOUTS:-}; do
        best_flights "$dir" $same "$layout" "$FLIGHTS" --layout "$layout"
    done
done
