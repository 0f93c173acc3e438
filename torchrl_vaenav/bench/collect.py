"""Collection speed with several envs: one env, ``num_workers`` batched envs encoding in the main process or
in each worker, and the Ray collector.

For each setting, the trainer's own collection (:meth:`Trainer.make_collection`: the exploration policy, the
model's state construction, weights sent after every batch) runs ``frames`` frames after one warm-up batch;
settings take turns, ``repeats`` times, and the median frames/s of each is reported with its ratio to one
env. No updates run: this is the collection side of a training step (``bench train`` shows the rest).
"""

from __future__ import annotations

import statistics
import tempfile
import time

import torch

from torchrl_vaenav.config import TrainConfig
from torchrl_vaenav.training import Trainer


def _settings(workers: int, ray: bool) -> dict[str, dict]:
    settings = {"1 env": {"num_workers": 1}}
    if workers > 1:
        settings[f"{workers} envs, encode in main"] = {"num_workers": workers, "encode": "main"}
        settings[f"{workers} envs, encode in workers"] = {"num_workers": workers, "encode": "worker"}
        if ray:
            settings[f"{workers} Ray collectors"] = {"num_workers": workers, "backend": "ray"}
    return settings


def _frames_per_s(model: str, frames: int, batch: int, collector: dict) -> float:
    with tempfile.TemporaryDirectory() as out:
        cfg = TrainConfig()
        cfg.model.name, cfg.output_dir, cfg.logger.backend, cfg.progress = model, out, "csv", False
        cfg.collector.frames_per_batch = batch
        for name, value in collector.items():
            setattr(cfg.collector, name, value)
        trainer = Trainer(cfg)
        collection = trainer.make_collection(total_frames=frames + batch, init_random_frames=0)
        try:
            batches = iter(collection)
            next(batches)  # workers started, first reset done
            t0 = time.perf_counter()
            n = 0
            for data in batches:
                n += data.numel()
                collection.update_weights()
            return n / (time.perf_counter() - t0)
        finally:
            collection.shutdown()
            trainer.close()


def run(*, model: str, frames: int, workers: int, repeats: int, ray: bool) -> dict:
    settings = _settings(workers, ray)
    batch = 100 * workers
    rates: dict[str, list[float]] = {name: [] for name in settings}
    for _ in range(repeats):
        for name, collector in settings.items():
            rates[name].append(_frames_per_s(model, frames, batch, collector))
    one = statistics.median(rates["1 env"])
    return {
        "model": model,
        "frames_per_measurement": frames,
        "frames_per_batch": batch,
        "repeats": repeats,
        "torch_threads": torch.get_num_threads(),
        "frames_per_s_median": {name: round(statistics.median(r), 1) for name, r in rates.items()},
        "speed_up_over_1_env": {name: round(statistics.median(r) / one, 2) for name, r in rates.items()},
        "frames_per_s_all": {name: [round(x, 1) for x in r] for name, r in rates.items()},
    }
