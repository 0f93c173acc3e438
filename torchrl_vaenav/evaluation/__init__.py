"""Test flights, the paper's metrics (Equation 2) and tables."""

from torchrl_vaenav.evaluation.flights import fly_controller, fly_policy, fly_reference
from torchrl_vaenav.evaluation.metrics import (
    average_avoidance_rate,
    average_distance,
    avoidance_rates,
    side_collisions,
    success_rate,
    summarise,
    times_avoided,
)
from torchrl_vaenav.evaluation.records import FlightRecord
from torchrl_vaenav.evaluation.tables import flight_summary_line, flight_table

__all__ = [
    "FlightRecord",
    "average_avoidance_rate",
    "average_distance",
    "avoidance_rates",
    "flight_summary_line",
    "flight_table",
    "fly_controller",
    "fly_policy",
    "fly_reference",
    "side_collisions",
    "success_rate",
    "summarise",
    "times_avoided",
]
