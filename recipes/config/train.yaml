# Defaults follow the paper where it speaks (corridor, reward, 4 stacked frames, LSTM hidden 8, twin Q);
# see docs/training.md for every option and how the budget was chosen.
defaults:
  - _self_
  - model: stm
  - preset: default  # the budget; preset=quick shows learning in minutes

seed: 0
output_dir: runs/${env.layout}__${model.name}__${seed}
resume: false
checkpoint_every: 5000
progress: true
device: auto  # networks and updates: auto (cuda when available), cpu, cuda, cuda:N; envs stay on the CPU

env:
  layout: train
  control_hz: 5.0
  imu_noise: 0.0
  start_jitter: 0.3
  max_steps: null

vae:
  beta: 1.0
  lr: 1.0e-3
  batch_size: 32
  update_every: 10
  warmup_updates: 400
  freeze_after: null
  refresh_every: null

collector:
  frames_per_batch: 200
  exploration: gaussian
  exploration_scale: 0.2
  num_workers: 1  # envs collecting at once; frames_per_batch is split between them
  backend: local  # local (TorchRL ParallelEnv) or ray (TorchRL RayCollector, needs the cluster extra)
  encode: main  # local backend: VAE encode in the main process (main) or in each worker (worker)

replay_buffer:
  capacity: 50000
  batch_size: 128

optim:
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  utd_ratio: 1.0
  policy_noise: 0.2
  noise_clip: 0.5

logger:
  backend: wandb
  project: torchrl_vaenav
  mode: offline
  group: null

eval:
  every_frames: 5000
  flights: 10
  seed: 10000
  final_flights: 100

hydra:
  run:
    dir: ${output_dir}/hydra
  sweep:
    dir: runs/multirun
    subdir: ${hydra.job.num}
  job:
    chdir: false
