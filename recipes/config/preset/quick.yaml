# @package _global_
# Shows learning in at most 3 minutes on a 2-core CPU.
collector:
  total_frames: 4000
  init_random_frames: 1000
vae:
  warmup_updates: 100
eval:
  every_frames: 1000
  flights: 5
  final_flights: 10
checkpoint_every: 2000
