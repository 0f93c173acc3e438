# @package _global_
# The best recipe on corridors the pilot has not memorised: spread trained on a mix of corridors (a third of the
# resets the train corridor, a third shuffled orders of its obstacles, a third new random corridors), with a frozen
# VAE of the depth within 4 m fitted over random corridors and the train corridor (recipes/vae/bothnear4.pt) and half
# of each TD3 batch mirrored; best.pt is chosen on the periodic evaluation over new random corridors (the training
# layout, seeds eval.seed ...). Test corridors: the train and rearranged corridors and the held-out random corridors
# 1001-1003 (which the recipes before it were compared on: a development set by now, see docs/results.md).
defaults:
  - spread
  - _self_
env:
  layout: random
  train_share: 0.34
  shuffled_share: 0.33
vae:
  init: ${vaenav_vae:bothnear4}
optim:
  mirror: 0.5
plan:
  recipe: allnearmir
  checkpoint: best
  corridors: [train, rearranged, random-1001, random-1002, random-1003]
  bars: ["train.finish >= 0.95", "train.eq2 >= 0.95", "train.distance >= 34",
    "rearranged.finish >= 0.9", "rearranged.eq2 >= 0.85", "rearranged.distance >= 34",
    "random.finish >= 0.8", "random.eq2 >= 0.8", "random.distance >= 34",
    "every train.finish >= 0.7", "every rearranged.finish >= 0.7", "every random.finish >= 0.7"]
  departures: [finish as a truncation, frozen VAE of the depth within 4 m over random and train corridors,
    3-step targets, half of the training flights start before a random obstacle,
    a third each of train / shuffled / random corridors, half of each TD3 batch mirrored, best.pt chosen on random corridors]
