"""Loss modules."""

from torchrl_vaenav.objectives.vae import VAELoss, gaussian_kl

__all__ = ["VAELoss", "gaussian_kl"]
