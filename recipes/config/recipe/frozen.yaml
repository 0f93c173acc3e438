# @package _global_
# The paper's protocol (start line, fixed train corridor, Table 3's reward) with three departures that every later
# recipe keeps: the finish is a truncation (TD targets bootstrap beyond it), the VAE is fitted before RL on frames
# from poses spread over the corridor and then frozen (recipes/vae/spread.pt), and the TD targets are 3-step.
defaults:
  - paper
  - _self_
env:
  finish: truncate
vae:
  init: ${vaenav_vae:spread}
  train: false
optim:
  n_steps: 3
plan:
  recipe: frozen
  bars: ["train.eq2 >= 0.864", "train.distance >= 22.6", "train.finish >= 0.8", "rearranged.eq2 >= 0.70",
    "every train.eq2 >= 0.864", "every rearranged.eq2 >= 0.70"]
  departures: [finish as a truncation, frozen VAE fitted on poses over the corridor, 3-step targets]
