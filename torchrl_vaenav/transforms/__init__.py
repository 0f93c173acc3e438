"""TensorDict transforms: the VAE encoder, and the state stacks built from TorchRL's transforms."""

from torchrl_vaenav.transforms.stacks import MODELS, make_transforms
from torchrl_vaenav.transforms.vae_encode import VAEEncode

__all__ = ["MODELS", "VAEEncode", "make_transforms"]
