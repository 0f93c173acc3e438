"""Plain tensor-in, tensor-out networks, and the factory that wraps them into TensorDict modules."""

from torchrl_vaenav.models.agents import Actor, Critic, IdentityFront, LSTMFront, MobileNetFront, make_front
from torchrl_vaenav.models.factory import MODELS, ModelSpec, make_agent, make_exploration, model_spec
from torchrl_vaenav.models.vae import ConvVAE, Decoder, Encoder

__all__ = [
    "MODELS",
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
]
