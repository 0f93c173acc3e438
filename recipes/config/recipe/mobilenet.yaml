# @package _global_
# The paper's control group (section 4.5, Table 8: 8.4 m / 53.8% after 7,000 updates): MobileNetV2 grafted into TD3
# and trained end to end from pixels, at the paper's budget on a CPU: 3,000 random frames, then 7,000 frames with
# one TD3 update each at batch 32 (the paper's 128 is 4x the work per update), a checkpoint with the replay buffer
# at every 200 frames so that a run cut short continues. One MobileNetV2 is shared by the actor and the critics
# (model.trunk=shared, the model's default: trained by the critic's loss, read detached by the actor's; about a
# third of the passes of one network per actor, critic and target, model.trunk=separate; docs/results.md says why).
# Keep the runs outside the checkout so that a fresh checkout continues them:
#   python -m torchrl_vaenav study recipe=mobilenet seeds=0 lanes=1 root=/work/vaenav_runs
# (the same command continues a run cut short; docs/training.md). On a GPU: device=cuda replay_buffer.batch_size=128.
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
  departures: [batch 32 instead of 128, one MobileNetV2 shared by actor and critics (model.trunk=shared)]
