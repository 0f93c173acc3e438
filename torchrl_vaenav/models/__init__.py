"""Plain tensor-in, tensor-out networks."""

from torchrl_vaenav.models.vae import ConvVAE, Decoder, Encoder

__all__ = ["ConvVAE", "Decoder", "Encoder"]
