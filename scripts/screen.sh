#!/usr/bin/env bash
# One lane of the whole-corridor screens (docs/training.md, "Whole-corridor levers"): for one seed, each lever
# at the screening budget, one after another (resumable, like scripts/study.sh). Two lanes (seeds 0 and 1) fit
# two cores with one torch thread each:
#
#   OMP_NUM_THREADS=1 bash scripts/screen.sh 0 &  OMP_NUM_THREADS=1 bash scripts/screen.sh 1 &
#
# Runs land in runs/screens/stm_s10k[_<lever>]__<seed>; `python recipes/report.py --collect runs/screens
# --study results/screens --out docs/screens.md --img docs/img/screens --recipes none` reports them.
# SCREENS picks levers (default: all but bestshuf, bestlate and papershufvae, in the order below). The frozen-VAE
# levers use the committed results/vae_spread/vae.pt (python recipes/fit_vae.py --poses spread --out results/vae_spread
# remakes it), papershufvae results/vae_shuffled/vae.pt (the same with --layout shuffled: poses over corridors of
# every obstacle order); each waits for its VAE if it is being remade.
set -euo pipefail
cd "$(dirname "$0")/.."
seed=${1:?usage: scripts/screen.sh SEED}
BUDGET="collector.total_frames=10000 collector.init_random_frames=2000 vae.warmup_updates=200 vae.concurrent=false"
BUDGET+=" eval.every_frames=2500 eval.final_flights=0 logger.backend=csv"
VAE=${SCREEN_VAE:-results/vae_spread/vae.pt}
VAE_SHUFFLED=${SCREEN_VAE_SHUFFLED:-results/vae_shuffled/vae.pt}
declare -A LEVER=(
    [base]=""
    [spread]="env.start_spread=0.5"
    [trunc]="env.finish=truncate"
    [frozen]="vae.init=$VAE vae.train=false"
    [nstep]="optim.n_steps=3"
    [decay]="collector.exploration_final_scale=0.05"
    [paper]="env.finish=truncate vae.init=$VAE vae.train=false optim.n_steps=3"
    [best]="env.start_spread=0.5 env.finish=truncate vae.init=$VAE vae.train=false optim.n_steps=3"
    # best on a fresh obstacle order at every reset, appearance fixed (env.layout=shuffled): for the rearranged corridor
    [bestshuf]="env.start_spread=0.5 env.finish=truncate vae.init=$VAE vae.train=false optim.n_steps=3 env.layout=shuffled"
    # best with spread starts weighted toward the late slots (8 times as many before O9 as before O2): for O9
    [bestlate]="env.start_spread=0.5 env.start_weights=[1,2,3,4,5,6,7,8] env.finish=truncate vae.init=$VAE vae.train=false optim.n_steps=3"
    # paper with a VAE that has seen every obstacle order (the agent still trains on the train corridor only)
    [papershufvae]="env.finish=truncate vae.init=$VAE_SHUFFLED vae.train=false optim.n_steps=3"
)
for lever in ${SCREENS:-base spread best paper frozen trunc nstep decay}; do
    if [[ ! -v LEVER[$lever] ]]; then
        echo "scripts/screen.sh: unknown lever '$lever'; accepted: ${!LEVER[*]}" >&2
        exit 2
    fi
    for vae in "$VAE" "$VAE_SHUFFLED"; do
        if [[ ${LEVER[$lever]} == *"vae.init=$vae "* ]]; then
            while [[ ! -f $vae ]]; do sleep 30; done
        fi
    done
    tag=s10k${lever:+_$lever}
    [[ $lever == base ]] && tag=s10k
    STUDY_DIR=runs/screens STUDY_RUNS="stm:$seed" STUDY_TAG=$tag STUDY_EXTRA="$BUDGET ${LEVER[$lever]}" STUDY_BEST_LAYOUTS="train rearranged" \
        bash scripts/study.sh
done
