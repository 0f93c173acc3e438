"""Soak: a long real training run (env steps, TD3 and VAE updates) with its resident memory sampled
throughout; growth is measured from the end of the warm-up (the replay buffer full) to the end.

    python -m torchrl_vaenav.reliability soak --frames 100000 --utd-ratio 0.1     # 10,000 TD3 updates

The replay buffer's capacity is kept small (default 5,000) so that it is full early: its filling is
the one legitimate growth, and it ends with the warm-up.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from dataclasses import dataclass, field

from torchrl_vaenav.config import TrainConfig
from torchrl_vaenav.training import Trainer


def rss_mb() -> float:
    """This process's resident memory (MB), from /proc (Linux)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


@dataclass
class SoakReport:
    model: str
    frames: int = 0
    td3_updates: int = 0
    vae_updates: int = 0
    seconds: float = 0.0
    warmup_frames: int = 0
    rss_after_warmup_mb: float = 0.0
    rss_end_mb: float = 0.0
    rss_peak_mb: float = 0.0
    samples: list[tuple[int, float]] = field(default_factory=list)  # (frames, RSS MB)

    @property
    def growth(self) -> float:
        """Relative RSS growth from the end of the warm-up to the end (the median of the last 10% of samples)."""
        return self.rss_end_mb / self.rss_after_warmup_mb - 1.0 if self.rss_after_warmup_mb else float("nan")


def run(
    *,
    frames: int = 100_000,
    model: str = "stm",
    utd_ratio: float = 0.1,
    vae_update_every: int = 100,
    capacity: int = 5_000,
    warmup_fraction: float = 0.2,
    progress: bool = False,
) -> SoakReport:
    if frames < 1000 or not 0 < warmup_fraction < 1 or capacity < 200:
        raise ValueError(f"need frames >= 1000, capacity >= 200, 0 < warmup_fraction < 1; got {frames}, {capacity}")
    report = SoakReport(model=model)
    with tempfile.TemporaryDirectory() as out:
        cfg = TrainConfig()
        cfg.model.name = model
        cfg.output_dir = out
        cfg.collector.total_frames = frames
        batch = cfg.collector.frames_per_batch
        cfg.collector.init_random_frames = max(batch, min(capacity, frames // 10) // batch * batch)
        cfg.replay_buffer.capacity = capacity
        cfg.optim.utd_ratio = utd_ratio
        cfg.vae.update_every = vae_update_every
        cfg.vae.warmup_updates = 20
        cfg.eval.every_frames = 10**9
        cfg.eval.final_flights = 0
        cfg.checkpoint_every = 10**9
        cfg.logger.backend = "csv"
        cfg.progress = progress
        trainer = Trainer(cfg)
        stop = threading.Event()

        def sample() -> None:
            while not stop.wait(0.5):
                report.samples.append((trainer.counters.frames, rss_mb()))

        sampler = threading.Thread(target=sample, daemon=True)
        t0 = time.monotonic()
        sampler.start()
        try:
            trainer.run()
        finally:
            stop.set()
            sampler.join()
            trainer.close()
        report.seconds = time.monotonic() - t0
        c = trainer.counters
        report.frames, report.td3_updates, report.vae_updates = c.frames, c.td3_updates, c.vae_updates
    report.warmup_frames = max(int(warmup_fraction * frames), capacity)
    after = [m for f, m in report.samples if f >= report.warmup_frames]
    if len(after) < 4:
        raise RuntimeError(f"only {len(after)} memory samples after the warm-up; run more frames")
    tail = sorted(after[-max(2, len(after) // 10) :])
    head = sorted(after[: max(2, len(after) // 10)])
    report.rss_after_warmup_mb = head[len(head) // 2]
    report.rss_end_mb = tail[len(tail) // 2]
    report.rss_peak_mb = max(m for _, m in report.samples)
    return report
