# @package _global_
# A few seconds: for tests.
collector:
  total_frames: 400
  frames_per_batch: 100
  init_random_frames: 200
replay_buffer:
  batch_size: 32
vae:
  warmup_updates: 2
  batch_size: 8
eval:
  every_frames: 300
  flights: 1
  final_flights: 1
checkpoint_every: 200
logger:
  backend: csv
progress: false
