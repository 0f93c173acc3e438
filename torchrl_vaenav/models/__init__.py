"""Plain tensor-in, tensor-out networks, and the factory that wraps them into TensorDict modules."""

from torchrl_vaenav.models.agents import Actor, Critic, IdentityFront, LSTMFront, MobileNetFront
from torchrl_vaenav.models.factory import (
    IMU_DIM,
    LATENT_DIM,
    MODELS,
    TRUNKS,
    ModelSpec,
    make_agent,
    make_exploration,
    make_front,
    model_spec,
    resolve_trunk,
)
from torchrl_vaenav.models.vae import ConvVAE, Decoder, Encoder

__all__ = [
    "IMU_DIM",
    "LATENT_DIM",
    "MODELS",
    "TRUNKS",
    "Actor",
    "ConvVAE",
    "Critic",
    "Decoder",
    "Encoder",
    "IdentityFront",
    "LSTMFront",
    "MobileNetFront",
    "ModelSpec",
    "make_agent",
    "make_exploration",
    "make_front",
    "model_spec",
    "resolve_trunk",
]
