# @package _global_
# The train corridor solved: frozen with half of the training flights started in the gap before a random obstacle
# instead of at the start line (test flights still start at the start line). The main job (scripts/run.sh) trains it.
defaults:
  - frozen
  - _self_
env:
  start_spread: 0.5
plan:
  recipe: spread
  bars: ["train.finish >= 0.9", "train.eq2 >= 0.95", "train.distance >= 34"]
  departures: [finish as a truncation, frozen VAE fitted on poses over the corridor, 3-step targets,
    half of the training flights start before a random obstacle]
