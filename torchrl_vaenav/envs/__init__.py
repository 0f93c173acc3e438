"""TorchRL and gymnasium adapters over the corridor simulator."""

from torchrl_vaenav.envs.corridor import CorridorEnv
from torchrl_vaenav.envs.gym_env import CorridorGymEnv

__all__ = ["CorridorEnv", "CorridorGymEnv"]
