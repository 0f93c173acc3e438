"""Run logging: TorchRL's wandb logger (offline by default) and its CSV logger, side by side."""

from __future__ import annotations

import csv
import hashlib
import math
import os
import shutil
from pathlib import Path

from torchrl.record.loggers import CSVLogger

from torchrl_vaenav.checkpoint import atomic_write, write_json_atomic

SCALARS = "csv/scalars"
VIDEO_SUFFIXES = (".gif", ".mp4")


class RunLogger:
    """Logs scalars to ``<out>/csv/scalars/<name>.csv`` and, unless ``logger.backend == "csv"``, to a
    wandb run in ``<out>/wandb`` (``mode="offline"`` writes a run that ``wandb sync`` can upload later).

    The whole configuration is written to ``<out>/config.json`` (atomically and durably) and logged as the
    wandb run's config. On resume, CSV rows logged after the checkpoint's frame count are dropped first (each
    file rewritten atomically and durably), so curves continue without duplicates; the wandb run is resumed
    under the same id.
    """

    def __init__(self, out: Path, cfg, *, resume_step: int | None = None) -> None:
        self.out = Path(out)
        config = cfg.to_dict()
        write_json_atomic(self.out / "config.json", config)
        if resume_step is not None:
            _truncate_csv(self.out / SCALARS, resume_step)
        self.csv = CSVLogger(exp_name="csv", log_dir=str(self.out))
        self.wandb = None
        if cfg.logger.backend == "wandb" and cfg.logger.mode != "disabled":
            from torchrl.record.loggers.wandb import WandbLogger

            os.environ.setdefault("WANDB_SILENT", "true")
            # stable across processes, so a resumed run logs to the same wandb run
            digest = hashlib.sha1(str(self.out.resolve()).encode()).hexdigest()[:8]
            run_id = f"{cfg.model.name}-s{cfg.seed}-{digest}"
            self.wandb = WandbLogger(
                exp_name=f"{cfg.env.layout}__{cfg.model.name}__{cfg.seed}",
                offline=cfg.logger.mode == "offline",
                save_dir=str(self.out),
                id=run_id,
                project=cfg.logger.project,
                group=cfg.logger.group,
                config=config,
                resume="allow",
                log_env_packages=False,
            )

    def log(self, name: str, value: float, step: int) -> None:
        self.csv.log_scalar(name, float(value), step=step)
        if self.wandb is not None:
            self.wandb.log_scalar(name, float(value), step=step)

    def log_video(self, name: str, path: str | Path, step: int) -> Path:
        """Log a video file (a GIF or an MP4, e.g. from :func:`~torchrl_vaenav.evaluation.video.record_flight`)
        at ``step``: copied to ``<out>/csv/videos/<name>_<step>.<ext>``, where TorchRL's CSV logger keeps its
        videos, and logged to the wandb run as a ``wandb.Video`` on the ``<group>/step`` axis that the
        scalars of ``name``'s group use. The file is uploaded as it is: no moviepy, no re-encoding.
        Returns the copy's path."""
        path = Path(path)
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            raise ValueError(f"log_video takes a {' or '.join(VIDEO_SUFFIXES)} file, got {path.name!r}")
        if not path.is_file():
            raise FileNotFoundError(f"no video at {path}")
        copy = Path(self.csv.experiment.log_dir) / "videos" / f"{name}_{int(step)}{path.suffix.lower()}"
        copy.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, copy)
        if self.wandb is not None:
            import wandb

            group, sep, _ = name.rpartition("/")
            axis = f"{group}{sep}step"  # TorchRL's WandbLogger puts each group's scalars on this axis
            run = self.wandb.experiment
            run.define_metric(axis)
            run.define_metric(name, step_metric=axis)
            run.log({name: wandb.Video(str(copy), format=path.suffix.lower()[1:]), axis: int(step)})
        return copy

    def close(self) -> None:
        for f in self.csv.experiment.files.values():
            f.close()
        self.csv.experiment.files.clear()
        if self.wandb is not None:
            self.wandb.experiment.finish()
            self.wandb = None


def counters_record(counters) -> dict:
    """A run's counters (the trainer's ``Counters``) as ``summary.json`` and ``result.json`` hold them:
    ``best_eval`` is ``null`` while no evaluation has scored (the trainer starts it at -inf, which JSON
    cannot hold)."""
    record = dict(vars(counters))
    if not math.isfinite(record["best_eval"]):
        record["best_eval"] = None
    return record


def _scalar_files(folder: Path) -> list[Path]:
    """The CSV logger's files under ``folder``; not the hidden temporary files of a rewrite that a kill
    interrupted (``.<name>.<random>.tmp.csv``)."""
    return sorted(p for p in folder.glob("**/*.csv") if not p.name.startswith("."))


def _truncate_csv(folder: Path, step: int) -> None:
    for stale in folder.glob("**/.*.tmp.csv"):  # a rewrite below that a kill interrupted
        stale.unlink()
    for path in _scalar_files(folder):
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if r and int(float(r[0])) <= step]

        def write(tmp, rows=rows):
            with open(tmp, "w", newline="") as f:
                csv.writer(f).writerows(rows)

        atomic_write(path, write)


def read_scalars(out: Path) -> dict[str, list[tuple[int, float]]]:
    """Every logged scalar of a run: ``{"train/loss_qvalue": [(step, value), ...], ...}``.

    ``out`` is a run directory (``<out>/csv/scalars``) or a copy of its scalars (``<out>/scalars``).
    """
    folder = Path(out) / SCALARS
    if not folder.is_dir() and (Path(out) / "scalars").is_dir():
        folder = Path(out) / "scalars"
    if not folder.is_dir():
        raise FileNotFoundError(f"{out}: no logged scalars (expected {folder} or {Path(out) / 'scalars'})")
    result = {}
    for path in _scalar_files(folder):
        name = str(path.relative_to(folder).with_suffix(""))
        with open(path, newline="") as f:
            result[name] = [(int(float(s)), float(v)) for s, v in csv.reader(f)]
    return result
