"""torchrl_vaenav: TorchRL components for vision-guided UAV obstacle avoidance with VAE state learning."""

import gymnasium

__version__ = "0.1.0"

GYM_ID = "torchrl_vaenav/Corridor-v0"

if GYM_ID not in gymnasium.registry:
    gymnasium.register(id=GYM_ID, entry_point="torchrl_vaenav.envs.gym_env:CorridorGymEnv")
