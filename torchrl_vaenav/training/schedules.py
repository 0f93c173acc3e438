"""The training loop's schedules, all in env frames: what is due every N frames (:class:`Every`: evaluation,
checkpoint, buffer refresh), how many updates new frames earn (:class:`PerFrame`: ``optim.utd_ratio`` TD3 updates
and ``1 / vae.update_every`` VAE updates per frame), and the annealing of the exploration noise and the TD3
learning rates over ``collector.total_frames`` (:class:`Annealing`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["Annealing", "Every", "PerFrame", "start_after"]


def start_after(cfg) -> int:
    """Transitions the buffer of a ``TrainConfig``'s run holds before its first update: the random initial frames,
    and at least one batch of each lane."""
    return max(cfg.collector.init_random_frames, cfg.replay_buffer.batch_size, cfg.vae.batch_size)


class Every:
    """A schedule in env frames: due once each time the frame count passes the next multiple of ``every``."""

    def __init__(self, every: int | None, frames_done: int) -> None:
        self.every = every
        self.next = None if every is None else (frames_done // every + 1) * every

    def due(self, frames: int) -> bool:
        if self.next is None or frames < self.next:
            return False
        while self.next <= frames:
            self.next += self.every
        return True


class PerFrame:
    """How many updates new frames earn at ``rate`` updates per frame (the fraction carries over)."""

    def __init__(self, rate: float) -> None:
        self.rate, self.credit = rate, 0.0

    def earned(self, frames: int) -> int:
        self.credit += frames * self.rate
        n = int(self.credit)
        self.credit -= n
        return n


@dataclass
class Annealing:
    """The exploration noise decays with each frame (``collector.exploration_final_scale``: the policy's last
    module, an annealed :func:`~torchrl_vaenav.models.make_exploration`, steps by the frames); the actor's and
    critic's learning rates fall linearly from their base to ``lr_final_scale`` times it over ``total_frames``
    (``optim.lr_final_scale``). ``None`` leaves either as it is."""

    explore: torch.nn.Module
    optimizers: dict[str, torch.optim.Optimizer]
    base_lr: dict[str, float]  # "actor", "critic": the configured learning rates
    total_frames: int
    noise: bool  # collector.exploration_final_scale is set
    lr_final_scale: float | None

    @classmethod
    def of(cls, cfg, explore: torch.nn.Module, optimizers: dict) -> Annealing:
        """The annealing a ``TrainConfig`` asks for."""
        return cls(
            explore,
            optimizers,
            base_lr={"actor": cfg.optim.actor_lr, "critic": cfg.optim.critic_lr},
            total_frames=cfg.collector.total_frames,
            noise=cfg.collector.exploration_final_scale is not None,
            lr_final_scale=cfg.optim.lr_final_scale,
        )

    def step(self, new_frames: int, frames_done: int) -> None:
        """Decay the noise by ``new_frames``; set the learning rates for ``frames_done``."""
        if self.noise:
            self.explore[-1].step(new_frames)
        if self.lr_final_scale is not None:
            scale = 1.0 - (1.0 - self.lr_final_scale) * min(frames_done / self.total_frames, 1.0)
            for part, base in self.base_lr.items():
                for group in self.optimizers[part].param_groups:
                    group["lr"] = base * scale

    def actor_lr(self) -> float | None:
        """The actor's learning rate now, where it anneals (else ``None``: nothing to log)."""
        return None if self.lr_final_scale is None else self.optimizers["actor"].param_groups[0]["lr"]
