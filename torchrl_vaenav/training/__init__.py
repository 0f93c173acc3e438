"""Training: the VAE on its own (and, later, TD3 with the VAE alongside)."""

from torchrl_vaenav.training.vae_pretrain import collect_frames, depth_error_by_obstacle, depth_figure, fit_vae

__all__ = ["collect_frames", "depth_error_by_obstacle", "depth_figure", "fit_vae"]
