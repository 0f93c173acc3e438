#!/usr/bin/env bash
# Confirmation runs of the whole-corridor recipes at the default budget (TrainConfig's defaults: 40,000 frames),
# one recipe and seed per call, resumable like scripts/study.sh (a finished run is skipped, an interrupted one
# resumes from latest.pt). Two calls fit two cores with one torch thread each:
#
#   OMP_NUM_THREADS=1 bash scripts/confirm.sh best 0 &  OMP_NUM_THREADS=1 bash scripts/confirm.sh paper 0 &
#
# Recipes (docs/training.md, "Whole-corridor levers, screened"):
#   paper  the paper's protocol: start line, fixed train corridor, Table 3 reward; with the finish as a
#          truncation, a frozen VAE fitted on poses over the corridor, and 3-step targets
#   papernear  paper with a frozen VAE that reconstructs the depth clipped at 4 m (results/vae_near4/vae.pt:
#          `python recipes/fit_vae.py --frames 3000 --updates 1500 --poses spread --depth-range 4`): a latent of
#          what is near, not of the obstacles behind it
#   best   paper plus spread starts (env.start_spread=0.5), a departure from the paper's single start point
#   shuffled  best on a new obstacle order at every reset, appearance fixed (env.layout=shuffled): for the
#          rearranged corridor (test flights: the train and rearranged corridors, as for the others)
#   mixed  shuffled with half of the training resets on the train corridor (env.train_share=0.5): for both the
#          train and the rearranged corridor
#   random best on a new random corridor at every reset (env.layout=random); also flown 100 times on each of the
#          held-out random corridors 1001, 1002 and 1003 (eval/random-100N.csv, pooled by the report; best.pt's in
#          eval_best/, as for every random* and all* recipe)
#   randomvae  random with the frozen VAE fitted on poses over random corridors (results/vae_random/vae.pt:
#          `python recipes/fit_vae.py --poses spread --layout random`), which has seen their colours and textures
#   randommixed  randomvae with half of the training resets on the train corridor (env.train_share=0.5)
#   randomboth, randommixedboth  random and randommixed with the frozen VAE fitted on poses over random corridors
#          and the train corridor, 6,000 frames each (results/vae_both/vae.pt: `python recipes/fit_vae.py --poses
#          spread --layout random train --frames 12000 --updates 6000`)
#   all    randomboth with a third of the training resets on the train corridor and a third on shuffled corridors
#          (env.train_share=0.34 env.shuffled_share=0.33): the train, rearranged and held-out random corridors at once
#   allnear  all with a frozen VAE fitted over random corridors and the train corridor that reconstructs the depth
#          clipped at 4 m (results/vae_bothnear4/vae.pt: `python recipes/fit_vae.py --frames 6000 --updates 3000
#          --poses spread --layout random train --depth-range 4`)
#   alllr, papernearlr  all and papernear with the TD3 learning rates decaying linearly to a tenth over the run
#          (optim.lr_final_scale=0.1): late updates move the policy less
#   papernearsel  papernear with best.pt chosen on a periodic evaluation over the train corridor and shuffled
#          corridors (eval.layouts=[train,shuffled]; the training and the reward stay the paper's), held to the
#          paper protocol's bars with best.pt
#   papernearexp  papernearsel with exploration noise twice as strong at first, decaying to half the default over
#          the run (collector.exploration_scale=0.4 collector.exploration_final_scale=0.1): more varied approaches
#          to every obstacle early, cleaner flights late; the selection does not change the training, so latest.pt
#          is the exploration lever alone
#   papernearhi  papernearsel with exploration noise twice the default over the whole run
#          (collector.exploration_scale=0.4): papernearexp without its decay
#   papernearmir  papernearsel with half of each TD3 batch mirrored (optim.mirror=0.5: the frames flipped
#          left-right, the lateral IMU values and vy negated): the flights and the reward stay the paper's, the
#          learner also sees the corridor with every obstacle on the other side
#   papernearou  papernearsel with Ornstein-Uhlenbeck exploration noise of scale 0.3 (collector.exploration=ou
#          collector.exploration_scale=0.3: temporally correlated, so training flights drift sideways and reach
#          every obstacle from more places than independent noise lets them)
#   allnearmir  allnear with half of each TD3 batch mirrored (optim.mirror=0.5), as papernearmir
# A third argument names the model (default stm: single, continuous, stm), for the ordering under one recipe:
#
#   OMP_NUM_THREADS=1 bash scripts/confirm.sh paper 0 continuous &
#
# CONFIRM_EXTRA adds overrides that leave the recipe as it is, e.g. CONFIRM_EXTRA=optim.compile=true (the same
# losses compiled: CompiledTD3Loss, docs/training.md).
#
# Runs land in runs/confirm/<model>_<recipe>__<seed>, each flown 100 times on the train and rearranged corridors
# (latest.pt into eval/, best.pt into eval_best/); `python recipes/report.py --collect runs/confirm --study
# results/confirm --out docs/confirm.md --img docs/img/confirm` reports them.
set -euo pipefail
cd "$(dirname "$0")/.."
recipes="paper|papernear|best|shuffled|mixed|random|randomvae|randommixed|randomboth|randommixedboth|all|allnear|alllr|papernearlr|papernearsel|papernearexp|papernearhi|papernearmir|papernearou|allnearmir"
usage="usage: scripts/confirm.sh $recipes SEED [stm|continuous|single]"
recipe=${1:?$usage}
seed=${2:?$usage}
model=${3:-stm}
case $model in
    stm | continuous | single) ;;
    *) echo "scripts/confirm.sh: the model must be stm, continuous or single, got '$model'" >&2; exit 2 ;;
esac
VAE=${SCREEN_VAE:-results/vae_spread/vae.pt}
[[ $recipe == randomvae || $recipe == randommixed ]] && VAE=results/vae_random/vae.pt
[[ $recipe == randomboth || $recipe == randommixedboth || $recipe == all || $recipe == alllr ]] && VAE=results/vae_both/vae.pt
[[ $recipe == papernear* ]] && VAE=results/vae_near4/vae.pt
[[ $recipe == allnear || $recipe == allnearmir ]] && VAE=results/vae_bothnear4/vae.pt
PAPER="env.finish=truncate vae.init=$VAE vae.train=false optim.n_steps=3"
case $recipe in
    paper | papernear) LEVERS=$PAPER ;;
    papernearlr) LEVERS="$PAPER optim.lr_final_scale=0.1" ;;
    papernearsel) LEVERS="$PAPER eval.layouts=[train,shuffled]" ;;
    papernearhi) LEVERS="$PAPER eval.layouts=[train,shuffled] collector.exploration_scale=0.4" ;;
    papernearmir) LEVERS="$PAPER eval.layouts=[train,shuffled] optim.mirror=0.5" ;;
    papernearou) LEVERS="$PAPER eval.layouts=[train,shuffled] collector.exploration=ou collector.exploration_scale=0.3" ;;
    papernearexp) LEVERS="$PAPER eval.layouts=[train,shuffled] collector.exploration_scale=0.4 collector.exploration_final_scale=0.1" ;;
    best) LEVERS="$PAPER env.start_spread=0.5" ;;
    shuffled) LEVERS="$PAPER env.start_spread=0.5 env.layout=shuffled" ;;
    mixed) LEVERS="$PAPER env.start_spread=0.5 env.layout=shuffled env.train_share=0.5" ;;
    random | randomvae | randomboth) LEVERS="$PAPER env.start_spread=0.5 env.layout=random" ;;
    randommixed | randommixedboth) LEVERS="$PAPER env.start_spread=0.5 env.layout=random env.train_share=0.5" ;;
    all | allnear) LEVERS="$PAPER env.start_spread=0.5 env.layout=random env.train_share=0.34 env.shuffled_share=0.33" ;;
    allnearmir) LEVERS="$PAPER env.start_spread=0.5 env.layout=random env.train_share=0.34 env.shuffled_share=0.33 optim.mirror=0.5" ;;
    alllr) LEVERS="$PAPER env.start_spread=0.5 env.layout=random env.train_share=0.34 env.shuffled_share=0.33 optim.lr_final_scale=0.1" ;;
    *) echo "scripts/confirm.sh: the recipe must be one of $recipes, got '$recipe'" >&2; exit 2 ;;
esac
STUDY_DIR=runs/confirm STUDY_RUNS="$model:$seed" STUDY_TAG=$recipe STUDY_BEST_LAYOUTS="train rearranged" \
    STUDY_EXTRA="eval.final_flights=0 logger.backend=csv $LEVERS ${CONFIRM_EXTRA:-}" bash scripts/study.sh
dir=runs/confirm/${model}_${recipe}__$seed
if [[ ($recipe == random* || $recipe == all*) && -f $dir/result.json ]]; then
    source scripts/_venv.sh
    for corridor in 1001 1002 1003; do
        if [[ ! -f $dir/eval/random-$corridor.csv ]]; then
            echo "== evaluate $dir on the held-out random corridor $corridor"
            python recipes/evaluate.py "$dir/latest.pt" --layout random --layout-seed $corridor --flights 100 \
                --out "$dir/eval" || echo "!! evaluation of $dir on random corridor $corridor failed"
        fi
    done
    # best.pt on the same corridors (eval_best/), as scripts/study.sh flies it on STUDY_BEST_LAYOUTS
    source scripts/_best_flights.sh
    same=0
    if same_pilot "$dir"; then same=1; fi
    for corridor in 1001 1002 1003; do
        best_flights "$dir" $same random-$corridor 100 --layout random --layout-seed $corridor
    done
fi
