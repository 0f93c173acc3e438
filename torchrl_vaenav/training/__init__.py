"""Training: TD3 with the VAE beside it for the four models, and the VAE on its own.

Flying a trained agent needs none of this: :func:`torchrl_vaenav.agent_io.load_agent` and
:func:`torchrl_vaenav.envs.factory.make_env` live beside the checkpoint and env code.
"""

from torchrl_vaenav.agent_io import LoadedAgent, load_agent
from torchrl_vaenav.envs.factory import make_env
from torchrl_vaenav.evaluation.depth import depth_error_by_obstacle, depth_figure
from torchrl_vaenav.training.bookkeeping import TrainResult
from torchrl_vaenav.training.buffer import buffer_keys, loss_keys, make_replay_buffer, refresh_states
from torchrl_vaenav.training.td3 import (
    Trainer,
    make_collector,
    make_loss,
    make_optimizers,
    make_td3_agent,
    make_vae,
    train,
)
from torchrl_vaenav.training.vae_pretrain import collect_frames, collect_pose_frames, fit_vae

__all__ = [
    "LoadedAgent",
    "TrainResult",
    "Trainer",
    "buffer_keys",
    "collect_frames",
    "collect_pose_frames",
    "depth_error_by_obstacle",
    "depth_figure",
    "fit_vae",
    "load_agent",
    "loss_keys",
    "make_collector",
    "make_env",
    "make_loss",
    "make_optimizers",
    "make_replay_buffer",
    "make_td3_agent",
    "make_vae",
    "refresh_states",
    "train",
]
