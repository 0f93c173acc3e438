# @package _global_
# The default budget (see docs/training.md for how it was chosen).
collector:
  total_frames: 40000
  init_random_frames: 3000
