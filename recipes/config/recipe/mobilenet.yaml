# @package _global_
# The paper's control group (section 4.5, Table 8: 8.4 m / 53.8% after 7,000 updates): MobileNetV2 grafted into TD3
# and trained end to end from pixels, at the paper's budget on a CPU: 3,000 random frames, then 7,000 frames with
# one TD3 update each at batch 32 (the paper's 128 is 4x the work per update), a checkpoint with the replay buffer
# at every 200 frames so that a run cut short continues (put output_dir outside the checkout to keep it across
# checkouts: see docs/results.md). On a GPU: device=cuda replay_buffer.batch_size=128.
defaults:
  - paper
  - override /model: mobilenet
  - _self_
collector:
  total_frames: 10000
replay_buffer:
  batch_size: 32
checkpoint_every: 200
eval:
  every_frames: 1000
plan:
  recipe: mobilenet
  departures: [batch 32 instead of 128]
