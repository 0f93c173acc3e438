#!/usr/bin/env bash
# today's script (scripts/confirm.sh best 0 at the quick budget, 20 flights), run from a worktree of 5436502
set -e
cd /work/ref
export OMP_NUM_THREADS=1 PYTHONPATH=/work/ref
PY=/work/main/.venv/bin/python
dir=/work/cmp/old/stm_best__0
VAE=results/vae_spread/vae.pt
$PY recipes/train.py model=stm seed=0 output_dir=$dir resume=true progress=false eval.final_flights=0 logger.backend=csv \
  env.finish=truncate vae.init=$VAE vae.train=false optim.n_steps=3 env.start_spread=0.5 preset=quick
for layout in train rearranged; do
  $PY recipes/evaluate.py $dir/latest.pt --layout $layout --flights 20 --out $dir/eval
done
