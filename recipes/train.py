"""Train one of the four models with TD3 and the VAE beside it, then evaluate it.

    python recipes/train.py                        # the default stm model at the default budget
    python recipes/train.py model=single preset=quick
    python recipes/train.py -m model=single,continuous,stm seed=0,1,2   # a sweep (Hydra multirun)
    python recipes/train.py -m optim.actor_lr=1e-3,3e-4                  # one run folder per job
    python recipes/train.py output_dir=runs/stm resume=true             # continue runs/stm/latest.pt (if any)
    python recipes/train.py --help                 # the groups and every field with its default

Configuration groups: env, model, vae, collector, replay_buffer, optim, logger, eval. Their fields and
defaults are :class:`torchrl_vaenav.config.TrainConfig`, registered below as Hydra's schema
(``train_schema``); ``recipes/config`` holds only the wiring: the defaults list, the run folder, the
model and preset choices.

A single run writes to ``runs/<layout>__<model>__<seed>``. In a multirun each job appends its other
overrides (Hydra's ``job.override_dirname``, less the keys already in the name and those that do not
change the run), so ``-m optim.actor_lr=1e-3,3e-4`` gives two folders; its wandb runs share the group
named by the sweep's directory unless ``logger.group`` is set.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from torchrl_vaenav.checkpoint import CheckpointError, write_json_atomic
from torchrl_vaenav.config import TrainConfig, error_line, validate
from torchrl_vaenav.evaluation.tables import flight_summary_line
from torchrl_vaenav.run_logs import counters_record
from torchrl_vaenav.training import train


def job_suffix(mode: RunMode | None, override_dirname: str) -> str:
    """``"__" + override_dirname`` for a multirun job with overrides outside the run's name, else ``""``. It is one
    folder name: a ``/`` or ``\\`` in an override's value (``vae.init=results/a/vae.pt``), which would nest the
    job's run folder, is written ``%2F`` / ``%5C``, as in a URL."""
    if mode != RunMode.MULTIRUN or not override_dirname:
        return ""
    return "__" + override_dirname.replace("/", "%2F").replace("\\", "%5C")


def sweep_group(mode: RunMode | None, sweep_dir: str) -> str | None:
    """The wandb group of a multirun job: its sweep's directory; ``None`` for a single run."""
    return str(sweep_dir) if mode == RunMode.MULTIRUN else None


def register_schema() -> None:
    """The typed schema (``train_schema``, which train.yaml's defaults list starts from, so a wrong type or an
    unknown field fails at composition and ``--help`` shows every field) and the resolvers train.yaml uses."""
    ConfigStore.instance().store(name="train_schema", node=TrainConfig)
    OmegaConf.register_new_resolver("vaenav_job_suffix", job_suffix, replace=True)
    OmegaConf.register_new_resolver("vaenav_sweep_group", sweep_group, replace=True)


def with_schema(task):
    """Register again where the task runs: launchers such as submitit unpickle it in a fresh process."""

    @functools.wraps(task)
    def run(cfg: DictConfig):
        register_schema()
        return task(cfg)

    return run


register_schema()


def to_config(cfg: DictConfig) -> TrainConfig:
    """Hydra's config, checked against the typed :class:`TrainConfig` schema."""
    schema = OmegaConf.structured(TrainConfig)
    data = OmegaConf.to_container(cfg, resolve=True)
    data.pop("preset", None)
    merged = OmegaConf.merge(schema, data)
    return validate(OmegaConf.to_object(merged))


@hydra.main(config_path="config", config_name="train", version_base="1.3")
@with_schema
def main(cfg: DictConfig) -> None:
    try:
        config = to_config(cfg)
    except Exception as err:  # omegaconf's type errors and validate's ValueError: one line, before training
        print(f"error: {error_line(err)}", file=sys.stderr)
        sys.exit(2)
    try:
        result = train(config)
    except (FileExistsError, CheckpointError, FloatingPointError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    c, t = result.counters, result.timing
    print(
        f"\n{config.model.name}: {c.frames} env frames, {c.flights} flights, {c.td3_updates} TD3 updates, "
        f"{c.vae_updates} VAE updates, {c.train_seconds / 60:.1f} min of training"
        f"{' (interrupted: checkpoint saved)' if result.interrupted else ''}"
    )
    print(
        f"time: collect {t.collect:.0f} s, TD3 {t.td3:.0f} s, VAE {t.vae:.0f} s, refresh {t.refresh:.0f} s, "
        f"eval {t.eval:.0f} s, checkpoints {t.checkpoint:.0f} s"
    )
    if result.last_eval is not None and not result.interrupted:
        print(flight_summary_line(result.last_eval, title=f"final evaluation ({result.last_eval['flights']} flights)"))
    print(f"run directory: {Path(config.output_dir).resolve()}")
    print(result.disk_line())
    if result.interrupted:  # scripts/study.sh takes a result.json as "this run is finished": none here
        return
    # written last and atomically
    write_json_atomic(  # counters.best_eval: null while no evaluation scored
        Path(config.output_dir) / "result.json",
        {"counters": counters_record(c), "timing": vars(t), "last_eval": result.last_eval},
        default=str,
    )


if __name__ == "__main__":
    main()
