"""Train one of the four models with TD3 and the VAE beside it, then evaluate it.

    python recipes/train.py                        # the default stm model at the default budget
    python recipes/train.py model=single preset=quick
    python recipes/train.py -m model=single,continuous,stm seed=0,1,2   # a sweep (Hydra multirun)
    python recipes/train.py output_dir=runs/stm resume=true             # continue runs/stm/latest.pt (if any)

Configuration groups: env, model, vae, collector, replay_buffer, optim, logger, eval (recipes/config).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from torchrl_vaenav.checkpoint import CheckpointError
from torchrl_vaenav.config import TrainConfig, validate
from torchrl_vaenav.evaluation.tables import flight_summary_line
from torchrl_vaenav.training import train


def to_config(cfg: DictConfig) -> TrainConfig:
    """Hydra's config, checked against the typed :class:`TrainConfig` schema."""
    schema = OmegaConf.structured(TrainConfig)
    data = OmegaConf.to_container(cfg, resolve=True)
    data.pop("preset", None)
    merged = OmegaConf.merge(schema, data)
    return validate(OmegaConf.to_object(merged))


@hydra.main(config_path="config", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        config = to_config(cfg)
    except Exception as err:  # omegaconf validation errors and ours
        print(f"error: {err}", file=sys.stderr)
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
    (Path(config.output_dir) / "result.json").write_text(
        json.dumps({"counters": vars(c), "timing": vars(t), "last_eval": result.last_eval}, indent=2, default=str)
    )


if __name__ == "__main__":
    main()
