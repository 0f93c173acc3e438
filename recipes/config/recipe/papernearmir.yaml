# @package _global_
# The best recipe on the paper's protocol (the flights and the reward stay the paper's): frozen with a VAE that
# reconstructs only the depth within 4 m (recipes/vae/near4.pt), half of each TD3 batch mirrored about the corridor's
# centre plane (frames flipped left-right, lateral IMU values and vy negated), and best.pt chosen on a periodic
# evaluation over the train corridor and shuffled corridors, whose test flights the figures read.
defaults:
  - frozen
  - _self_
vae:
  init: ${vaenav_vae:near4}
optim:
  mirror: 0.5
eval:
  layouts: [train, shuffled]
plan:
  recipe: papernearmir
  checkpoint: best
  departures: [finish as a truncation, frozen VAE of the depth within 4 m, 3-step targets,
    half of each TD3 batch mirrored, best.pt chosen on train and shuffled corridors]
