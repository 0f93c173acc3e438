"""Training: TD3 with the VAE beside it for the four models, and the VAE on its own."""

from torchrl_vaenav.training.agent_io import LoadedAgent, load_agent
from torchrl_vaenav.training.td3 import Trainer, TrainResult, buffer_keys, make_env, train
from torchrl_vaenav.training.vae_pretrain import collect_frames, depth_error_by_obstacle, depth_figure, fit_vae

__all__ = [
    "LoadedAgent",
    "TrainResult",
    "Trainer",
    "buffer_keys",
    "collect_frames",
    "depth_error_by_obstacle",
    "depth_figure",
    "fit_vae",
    "load_agent",
    "make_env",
    "train",
]
