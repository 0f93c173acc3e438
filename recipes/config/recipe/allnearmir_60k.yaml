# @package _global_
# allnearmir_val trained for 60,000 frames instead of 40,000: the first lever that gained on the validation-side
# check corridors (docs/training.md, "Screen: 20,000 frames more"; its three seeds were extended from
# allnearmir_val's 40,000-frame runs with the study driver's extend=, which is the same training as one 60,000-frame
# run: same seeds, same schedules, the replay buffer carried over). Validation as allnearmir_val: best.pt chosen on
# random-3001..3020 by the finish share. The check corridors random-3021..3070 (two flights each) decide the next
# screens and choose no checkpoint. Tests, which choose nothing: train, rearranged, dev (random-1001..1003), fresh
# (random-5001..5010, 30 flights each) and `wide`, fifty random corridors no pilot had flown, random-6001..6050 (6
# flights each, 300 per run), declared here before any pilot flew them: ten corridors measure a run's finish share to
# about 13 points, fifty to about 6.
defaults:
  - allnearmir_val
  - _self_
collector:
  total_frames: 60000
plan:
  recipe: allnearmir_60k
  corridors: [train, rearranged, random-1001..1003, random-5001..5010, random-6001..6050]
  flights: {random-5001..5010: 30, random-6001..6050: 6}
  sets: {dev: [random-1001..1003], fresh: [random-5001..5010], wide: [random-6001..6050]}
  check: [random-3021..3070]
  check_flights: 2
  bars: ["train.finish >= 0.95", "train.eq2 >= 0.95", "train.distance >= 34",
    "rearranged.finish >= 0.9", "rearranged.eq2 >= 0.85", "rearranged.distance >= 34",
    "dev.finish >= 0.8", "dev.eq2 >= 0.8", "dev.distance >= 34",
    "fresh.finish >= 0.8", "fresh.eq2 >= 0.8", "fresh.distance >= 34",
    "wide.finish >= 0.8", "wide.eq2 >= 0.8", "wide.distance >= 34",
    "every train.finish >= 0.7", "every rearranged.finish >= 0.7", "every dev.finish >= 0.7",
    "every fresh.finish >= 0.7", "every wide.finish >= 0.7"]
  departures: [finish as a truncation, frozen VAE of the depth within 4 m over random and train corridors,
    3-step targets, half of the training flights start before a random obstacle,
    a third each of train / shuffled / random corridors, half of each TD3 batch mirrored,
    best.pt chosen on the validation corridors random-3001..3020, 60000 frames]
