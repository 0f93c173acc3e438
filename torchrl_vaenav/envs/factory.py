"""Building the env of a training configuration: the corridor, then the model's state construction.

Training, evaluation and deployment all build their envs here, so flying a checkpoint needs no trainer.
"""

from __future__ import annotations

from torchrl.envs import Compose, InitTracker, RewardSum, TransformedEnv

from torchrl_vaenav.config import TrainConfig, layout_mix
from torchrl_vaenav.envs.corridor import CorridorEnv
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.sim.layouts import LayoutSpec
from torchrl_vaenav.transforms import make_transforms

EPISODE_REWARD = "episode_reward"  # RewardSum's output: the flight's reward so far


def make_base_env(
    cfg: TrainConfig,
    seed: int,
    *,
    layout: LayoutSpec | None = None,
    layout_seed: int | None = None,
    training: bool = False,
    frames: int = 0,
) -> CorridorEnv:
    """The configured :class:`CorridorEnv`, without transforms.

    ``layout`` (and ``layout_seed`` for ``"random"`` or ``"shuffled"``) override the configuration's layout.
    Only a ``training`` env spreads its starts (``env.start_spread``), any other starts at the start line; only a
    ``training`` env of the configured layout mixes in the train corridor (``env.train_share``) and
    shuffled corridors (``env.shuffled_share``), or with ``env.curriculum`` the mix of its stage after ``frames``
    env frames (:func:`~torchrl_vaenav.config.layout_mix`; the trainer moves the envs on to the next stages).
    """
    mixes = training and layout is None
    train_share, shuffled_share = layout_mix(cfg.env, frames) if mixes else (0.0, 0.0)
    return CorridorEnv(
        seed=seed,
        layout=cfg.env.layout if layout is None else layout,
        layout_seed=layout_seed,
        control_hz=cfg.env.control_hz,
        imu_noise=cfg.env.imu_noise,
        start_jitter=cfg.env.start_jitter,
        max_steps=cfg.env.max_steps,
        start_spread=cfg.env.start_spread if training else 0.0,
        start_weights=tuple(cfg.env.start_weights) if training and cfg.env.start_weights is not None else None,
        start_obstacle_weights=(
            tuple(cfg.env.start_obstacle_weights) if training and cfg.env.start_obstacle_weights is not None else None
        ),
        finish=cfg.env.finish,
        train_share=train_share,
        shuffled_share=shuffled_share,
    )


def make_state_transforms(cfg: TrainConfig, vae: ConvVAE | None, *, training: bool = False) -> Compose:
    """The model's state construction (:func:`~torchrl_vaenav.transforms.make_transforms`), then
    ``InitTracker`` and ``RewardSum``. A ``training`` env with ``optim.mirror`` also builds ``state_mirror``."""
    mirror = training and cfg.optim.mirror > 0
    stack = make_transforms(cfg.model.name, vae, frames=cfg.model.frames, mirror=mirror)  # alive while its steps move
    return Compose(*stack, InitTracker(), RewardSum())


def make_env(
    cfg: TrainConfig,
    vae: ConvVAE | None,
    *,
    seed: int,
    layout: LayoutSpec | None = None,
    layout_seed: int | None = None,
    training: bool = False,
) -> TransformedEnv:
    """``CorridorEnv`` with the model's state construction, ``InitTracker`` and ``RewardSum`` (see
    :func:`make_base_env` and :func:`make_state_transforms` for what ``training`` changes).

    Examples:
        >>> from torchrl_vaenav.config import TrainConfig, layout_mix
        >>> from torchrl_vaenav.models import ConvVAE
        >>> env = make_env(TrainConfig(), ConvVAE(), seed=0)
        >>> env.reset()["state"].shape
        torch.Size([4, 42])
    """
    base = make_base_env(cfg, seed, layout=layout, layout_seed=layout_seed, training=training)
    return TransformedEnv(base, make_state_transforms(cfg, vae, training=training))
