# @package _global_
# allnearmir under issue 42's protocol, declared before its runs start. Validation: best.pt is chosen on twenty fixed
# random corridors, random-3001..3020 (two flights each per periodic evaluation), never on a corridor reported as a
# test. Tests, which choose nothing: the train and rearranged corridors; the set `dev`, the random corridors
# 1001-1003 (100 flights each), on which the recipes before this one were compared and chosen (a development set by
# now); the set `fresh`, ten random corridors never flown before, 5001-5010 (30 flights each), flown once per
# finished run. A recipe of its own, not an edit of allnearmir: the committed allnearmir runs (results/confirm) are
# judged by allnearmir.yaml's plan, whose best.pt was chosen on the training layout; they keep it.
# Five flights per validation corridor (100 per evaluation) and best.pt by the finish share since its 3-seed confirm
# (docs/training.md): its first run, `stm_allnearmir_val__0`, flew two (40 flights, the default rule eq2).
defaults:
  - allnearmir
  - _self_
eval:
  layouts: [random-3001..3020]
  flights: 5
  select: finish
plan:
  recipe: allnearmir_val
  corridors: [train, rearranged, random-1001..1003, random-5001..5010]
  flights: {random-5001..5010: 30}
  sets: {dev: [random-1001..1003], fresh: [random-5001..5010]}
  bars: ["train.finish >= 0.95", "train.eq2 >= 0.95", "train.distance >= 34",
    "rearranged.finish >= 0.9", "rearranged.eq2 >= 0.85", "rearranged.distance >= 34",
    "dev.finish >= 0.8", "dev.eq2 >= 0.8", "dev.distance >= 34",
    "fresh.finish >= 0.8", "fresh.eq2 >= 0.8", "fresh.distance >= 34",
    "every train.finish >= 0.7", "every rearranged.finish >= 0.7", "every dev.finish >= 0.7",
    "every fresh.finish >= 0.7"]
  departures: [finish as a truncation, frozen VAE of the depth within 4 m over random and train corridors,
    3-step targets, half of the training flights start before a random obstacle,
    a third each of train / shuffled / random corridors, half of each TD3 batch mirrored,
    best.pt chosen on the validation corridors random-3001..3020]
