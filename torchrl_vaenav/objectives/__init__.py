"""Loss modules."""

from torchrl_vaenav.objectives.shared_trunk import SharedTrunkTD3Loss
from torchrl_vaenav.objectives.td3 import CompiledTD3Loss
from torchrl_vaenav.objectives.vae import VAELoss, gaussian_kl

__all__ = ["CompiledTD3Loss", "SharedTrunkTD3Loss", "VAELoss", "gaussian_kl"]
