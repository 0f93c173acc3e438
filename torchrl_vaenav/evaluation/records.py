"""Per-flight records: what one test flight did, as plain data."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FlightRecord:
    """One test flight.

    Attributes:
        seed: the seed of the flight's start jitter.
        layout: the order of obstacle ids flown.
        distance: distance flown along x (m).
        obstacles_passed: obstacles passed, in layout order.
        collided_obstacle: id of the obstacle hit (1..9), 0 for walls/floor/ceiling, -1 for none.
        side_collision: the collision was a side collision (paper section 4.7).
        steps: control steps flown.
        success: reached the end of the corridor.
    """

    seed: int
    layout: tuple[int, ...]
    distance: float
    obstacles_passed: int
    collided_obstacle: int
    side_collision: bool
    steps: int
    success: bool
