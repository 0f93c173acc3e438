"""Typed, grouped training configuration. Only factories and the training function read it.

Hydra (``recipes/train.py``) fills these dataclasses from ``recipes/config``; Python code can build
them directly. :func:`validate` rejects impossible values with a message naming the field.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field

import torch

from torchrl_vaenav.models.factory import MODELS
from torchrl_vaenav.sim.layouts import parse_order

EXPLORATIONS = ("gaussian", "ou")
BACKENDS = ("local", "ray")  # collector.backend
ENCODES = ("main", "worker")  # collector.encode


@dataclass
class EnvConfig:
    """The corridor (any :class:`~torchrl_vaenav.sim.SimConfig` field of the same name)."""

    layout: str = "train"
    control_hz: float = 5.0
    imu_noise: float = 0.0
    start_jitter: float = 0.3
    max_steps: int | None = None


@dataclass
class ModelConfig:
    """Which of the four models, and its state construction."""

    name: str = "stm"
    frames: int = 4


@dataclass
class VAEConfig:
    """The VAE trained beside TD3 (ignored by ``mobilenet``)."""

    beta: float = 1.0
    lr: float = 1e-3
    batch_size: int = 32
    update_every: int = 10  # env frames between two VAE updates
    warmup_updates: int = 400  # VAE updates on the random initial frames before TD3 starts
    freeze_after: int | None = None  # stop training the VAE after this many updates
    refresh_every: int | None = None  # re-encode the buffer's states with the current encoder every N frames


@dataclass
class CollectorConfig:
    total_frames: int = 40_000
    frames_per_batch: int = 200
    init_random_frames: int = 3_000
    exploration: str = "gaussian"
    exploration_scale: float = 0.2
    num_workers: int = 1  # envs collecting at once (frames_per_batch is split between them)
    backend: str = "local"  # local: TorchRL batched env in this process's collector; ray: RayCollector
    encode: str = "main"  # local backend: VAE encode in the main process (main) or in each worker (worker)


@dataclass
class ReplayBufferConfig:
    capacity: int = 50_000
    batch_size: int = 128


@dataclass
class OptimConfig:
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    utd_ratio: float = 1.0  # TD3 updates per env frame
    policy_noise: float = 0.2
    noise_clip: float = 0.5


@dataclass
class LoggerConfig:
    backend: str = "wandb"  # wandb (offline) or csv
    project: str = "torchrl_vaenav"
    mode: str = "offline"
    group: str | None = None


@dataclass
class EvalConfig:
    every_frames: int = 5_000
    flights: int = 10
    seed: int = 10_000  # test flights use seeds seed, seed + 1, ...
    final_flights: int = 100


@dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    vae: VAEConfig = field(default_factory=VAEConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    replay_buffer: ReplayBufferConfig = field(default_factory=ReplayBufferConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    seed: int = 0
    output_dir: str = "runs/default"
    resume: bool = False
    checkpoint_every: int = 5_000  # env frames
    progress: bool = True
    device: str = "auto"  # where the networks and updates run: auto (cuda when available), cpu, cuda, cuda:N

    def to_dict(self) -> dict:
        return asdict(self)


def _positive(name: str, value, *, integer: bool = False, allow_zero: bool = False) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if integer:
        ok = ok and float(value).is_integer()
    if not ok:
        kind = "integer" if integer else "number"
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite {kind} {bound}, got {value!r}")


def resolve_device(name: str) -> torch.device:
    """``auto`` -> ``cuda`` when torch sees a GPU, else ``cpu``; ``cpu``, ``cuda`` and ``cuda:N`` as given."""
    if not isinstance(name, str) or not re.fullmatch(r"auto|cpu|cuda(:\d+)?", name):
        raise ValueError(f"device: unknown {name!r}; accepted: 'auto', 'cpu', 'cuda', 'cuda:N'")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device={name!r}, but torch sees no CUDA device here; use device=cpu or device=auto")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(f"device={name!r}, but torch sees {torch.cuda.device_count()} CUDA device(s)")
    return device


def validate(cfg: TrainConfig) -> TrainConfig:
    """Check every value; raise ``ValueError`` naming the field and what is accepted."""
    if cfg.model.name not in MODELS:
        raise ValueError(f"model.name: unknown model {cfg.model.name!r}; accepted: {list(MODELS)}")
    parse_order(cfg.env.layout)
    _positive("model.frames", cfg.model.frames, integer=True)
    _positive("env.control_hz", cfg.env.control_hz)
    for name in ("beta", "lr"):
        _positive(f"vae.{name}", getattr(cfg.vae, name))
    for name in ("batch_size", "update_every"):
        _positive(f"vae.{name}", getattr(cfg.vae, name), integer=True)
    _positive("vae.warmup_updates", cfg.vae.warmup_updates, integer=True, allow_zero=True)
    for name in ("freeze_after", "refresh_every"):
        if getattr(cfg.vae, name) is not None:
            _positive(f"vae.{name}", getattr(cfg.vae, name), integer=True)
    for name in ("total_frames", "frames_per_batch"):
        _positive(f"collector.{name}", getattr(cfg.collector, name), integer=True)
    _positive("collector.num_workers", cfg.collector.num_workers, integer=True)
    if cfg.collector.frames_per_batch % cfg.collector.num_workers:
        raise ValueError(
            f"collector.frames_per_batch ({cfg.collector.frames_per_batch}) must be a multiple of "
            f"collector.num_workers ({cfg.collector.num_workers})"
        )
    if cfg.collector.backend not in BACKENDS:
        raise ValueError(f"collector.backend: unknown {cfg.collector.backend!r}; accepted: {list(BACKENDS)}")
    if cfg.collector.encode not in ENCODES:
        raise ValueError(f"collector.encode: unknown {cfg.collector.encode!r}; accepted: {list(ENCODES)}")
    _positive("collector.init_random_frames", cfg.collector.init_random_frames, integer=True, allow_zero=True)
    _positive("collector.exploration_scale", cfg.collector.exploration_scale, allow_zero=True)
    if cfg.collector.exploration not in EXPLORATIONS:
        raise ValueError(
            f"collector.exploration: unknown {cfg.collector.exploration!r}; accepted: {list(EXPLORATIONS)}"
        )
    _positive("replay_buffer.capacity", cfg.replay_buffer.capacity, integer=True)
    _positive("replay_buffer.batch_size", cfg.replay_buffer.batch_size, integer=True)
    if cfg.replay_buffer.batch_size > cfg.replay_buffer.capacity:
        raise ValueError(
            f"replay_buffer.batch_size ({cfg.replay_buffer.batch_size}) is larger than replay_buffer.capacity "
            f"({cfg.replay_buffer.capacity})"
        )
    if cfg.vae.batch_size > cfg.replay_buffer.capacity:
        raise ValueError(f"vae.batch_size ({cfg.vae.batch_size}) is larger than replay_buffer.capacity")
    for name in ("actor_lr", "critic_lr", "tau", "utd_ratio"):
        _positive(f"optim.{name}", getattr(cfg.optim, name))
    _positive("optim.gamma", cfg.optim.gamma)
    if not 0 < cfg.optim.gamma < 1:
        raise ValueError(f"optim.gamma must lie in (0, 1), got {cfg.optim.gamma!r}")
    if cfg.optim.tau > 1:
        raise ValueError(f"optim.tau must be at most 1, got {cfg.optim.tau!r}")
    if cfg.logger.backend not in ("wandb", "csv"):
        raise ValueError(f"logger.backend: unknown {cfg.logger.backend!r}; accepted: ['wandb', 'csv']")
    if cfg.logger.mode not in ("offline", "online", "disabled"):
        raise ValueError(f"logger.mode: unknown {cfg.logger.mode!r}; accepted: ['offline', 'online', 'disabled']")
    _positive("eval.every_frames", cfg.eval.every_frames, integer=True)
    _positive("eval.flights", cfg.eval.flights, integer=True)
    _positive("eval.final_flights", cfg.eval.final_flights, integer=True, allow_zero=True)
    _positive("checkpoint_every", cfg.checkpoint_every, integer=True)
    device = resolve_device(cfg.device)
    workers_run_policy = cfg.collector.backend == "ray" or cfg.collector.encode == "worker"
    if device.type != "cpu" and cfg.collector.num_workers > 1 and workers_run_policy:
        raise ValueError(
            f"device={cfg.device!r} ({device}) runs the policy in the main process: collector workers that run "
            "the policy themselves (collector.encode=worker, collector.backend=ray) are CPU-only; "
            "use collector.encode=main"
        )
    return cfg
