"""TensorDict transforms: the VAE encoder, the mirror image of a frame, and the state stacks built from TorchRL's
transforms."""

from torchrl_vaenav.models import MODELS  # the registry that defines each model's state
from torchrl_vaenav.transforms.mirror import MirrorLateral, mirror_share
from torchrl_vaenav.transforms.stacks import make_transforms
from torchrl_vaenav.transforms.vae_encode import VAEEncode

__all__ = ["MODELS", "MirrorLateral", "VAEEncode", "make_transforms", "mirror_share"]
