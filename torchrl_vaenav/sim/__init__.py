"""The corridor simulator: pybullet and numpy only (no torch)."""

from torchrl_vaenav.sim.config import SimConfig
from torchrl_vaenav.sim.layouts import REARRANGED_ORDER, TRAIN_ORDER, Layout, make_layout, parse_order
from torchrl_vaenav.sim.obstacles import OBSTACLES
from torchrl_vaenav.sim.reference import ReferencePolicy
from torchrl_vaenav.sim.simulator import CorridorSim, Events, Observation

__all__ = [
    "OBSTACLES",
    "REARRANGED_ORDER",
    "TRAIN_ORDER",
    "CorridorSim",
    "Events",
    "Layout",
    "Observation",
    "ReferencePolicy",
    "SimConfig",
    "make_layout",
    "parse_order",
]
