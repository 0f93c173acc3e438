# Hydra's wiring only: every field and its default is torchrl_vaenav/config.py's TrainConfig (registered as
# `train_schema` in recipes/train.py; `python recipes/train.py --help` lists them). Defaults follow the
# paper where it speaks (corridor, reward, 4 stacked frames, LSTM hidden 8, twin Q); see docs/training.md.
defaults:
  - train_schema
  - _self_
  - model: stm
  - recipe: paper  # what is trained and how it is judged (recipes/config/recipe/<name>.yaml); paper: the defaults
  - preset: default  # the budget; preset=quick shows learning in minutes
  - speed: default  # speed=fast: compiled losses and two collector workers (one run alone on a 2-core machine)

# a single run: runs/<recipe>__<model>__<seed> (runs/paper__stm__0); a multirun job appends its other overrides
output_dir: runs/${plan.recipe}__${model.name}__${seed}${vaenav_job_suffix:${hydra:mode},${hydra:job.override_dirname}}

logger:
  group: ${vaenav_sweep_group:${hydra:mode},${hydra:sweep.dir}}  # a multirun's jobs share one wandb group

hydra:
  help:
    header: |
      ${hydra.help.app_name}: train one model with TD3 and the VAE beside it, then evaluate it (examples: recipes/train.py).
      Every field below and its default is torchrl_vaenav.config.TrainConfig (see docs/training.md); set one with
      group.field=value, pick a model or a budget with model=... preset=..., sweep with -m.
  run:
    dir: ${output_dir}/hydra
  sweep:
    dir: runs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
    config:
      override_dirname:
        # in the run's name already (seed, model, recipe), or not changing the run (resuming a sweep finds the same
        # folders): torchrl_vaenav.config.NOT_LEARNING's keys marked as the same run
        exclude_keys: ${vaenav_unnamed_keys:seed,model,recipe}
