"""The smallest training configuration the tests use (a few seconds on a CPU)."""

from torchrl_vaenav.config import TrainConfig


def smoke(tmp_path, model="single", **changes) -> TrainConfig:
    cfg = TrainConfig()
    cfg.model.name = model
    cfg.output_dir = str(tmp_path / model)
    cfg.collector.total_frames, cfg.collector.frames_per_batch, cfg.collector.init_random_frames = 300, 100, 100
    cfg.replay_buffer.batch_size, cfg.vae.batch_size, cfg.vae.warmup_updates = 16, 8, 2
    # room for every smoke run's frames; the default 50,000 reserves 3.2 GB of address space per Trainer, and a
    # Trainer the test suite no longer needs is freed only at a full garbage collection (reference cycles)
    cfg.replay_buffer.capacity = 2000
    cfg.eval.every_frames, cfg.eval.flights, cfg.eval.final_flights = 200, 1, 1
    cfg.checkpoint_every, cfg.logger.backend, cfg.progress = 100, "csv", False
    cfg.optim.utd_ratio = 0.2
    for path, value in changes.items():
        group, _, name = path.rpartition(".")
        setattr(getattr(cfg, group) if group else cfg, name, value)
    return cfg
