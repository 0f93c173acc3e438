#!/usr/bin/env bash
# the same run through recipe=spread and the study driver
set -e
cd /work/main
export OMP_NUM_THREADS=1
.venv/bin/python -m torchrl_vaenav study recipe=spread seeds=0 lanes=1 root=/work/cmp/new preset=quick eval.final_flights=20
