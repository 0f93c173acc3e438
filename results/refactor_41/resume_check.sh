#!/bin/bash
# resume_check.sh CHECKOUT OUTPUT_DIR [RESUME_CHECKOUT]: train 300 frames with CHECKOUT's code, remove result.json
# (as for a run stopped at its checkpoint), then resume to 600 frames with RESUME_CHECKOUT's code (default: CHECKOUT)
set -e
first=$1; out=$2; second=${3:-$1}
args="model=stm preset=smoke eval.final_flights=3 optim.mirror=0.5 eval.layouts=[train,random] replay_buffer.keep_last_dump=true"
cd "$first"
PYTHONPATH=$first OMP_NUM_THREADS=1 /work/main/.venv/bin/python recipes/train.py $args collector.total_frames=300 output_dir=$out
rm -f "$out/result.json" "$out/final_eval.json"
cd "$second"
PYTHONPATH=$second OMP_NUM_THREADS=1 /work/main/.venv/bin/python recipes/train.py $args collector.total_frames=600 resume=true output_dir=$out
