"""Corridor frame, boxes and free rectangles.

Frame: ``x`` forward along the corridor (m), ``y`` to the left (m, 0 on the centre line), ``z`` up
(m, 0 on the floor). The corridor spans ``y`` in [-2.5, 2.5] and ``z`` in [0, 5]; the flight runs
from ``x = 0`` to ``x = 36``.
"""

from __future__ import annotations

from dataclasses import dataclass

CORRIDOR_LENGTH = 36.0  # m, flight distance from the start line to the finish line
CORRIDOR_WIDTH = 5.0  # m
CORRIDOR_HEIGHT = 5.0  # m
HALF_WIDTH = CORRIDOR_WIDTH / 2
OBSTACLE_SPACING = 4.0  # m between obstacle centres
FIRST_OBSTACLE_X = 3.0  # m, centre of the first obstacle; the n-th sits at 3 + 4 (n - 1)
MAX_OBSTACLES = 9


def obstacle_x(slot: int) -> float:
    """Centre ``x`` (m) of the obstacle in slot ``slot`` (0-based)."""
    return FIRST_OBSTACLE_X + OBSTACLE_SPACING * slot


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle in the (y, z) cross-section of the corridor (m)."""

    y0: float
    y1: float
    z0: float
    z1: float

    @property
    def centre(self) -> tuple[float, float]:
        return (0.5 * (self.y0 + self.y1), 0.5 * (self.z0 + self.z1))

    @property
    def half_size(self) -> float:
        """Half of the smaller side (m): how far the centre is from the nearest edge."""
        return 0.5 * min(self.y1 - self.y0, self.z1 - self.z0)

    def shifted(self, dy: float) -> Rect:
        """Shift by ``dy`` in y; an edge on a corridor wall stays on it; clipped to the corridor."""
        y0 = self.y0 if self.y0 <= -HALF_WIDTH else max(self.y0 + dy, -HALF_WIDTH)
        y1 = self.y1 if self.y1 >= HALF_WIDTH else min(self.y1 + dy, HALF_WIDTH)
        return Rect(y0, y1, self.z0, self.z1)

    def is_empty(self) -> bool:
        return self.y1 <= self.y0 or self.z1 <= self.z0


@dataclass(frozen=True)
class Box:
    """A box: its cross-section ``rect`` extruded over ``x`` in [x0, x1] (m, absolute)."""

    rect: Rect
    x0: float
    x1: float

    @property
    def centre(self) -> tuple[float, float, float]:
        yc, zc = self.rect.centre
        return (0.5 * (self.x0 + self.x1), yc, zc)

    @property
    def half_extents(self) -> tuple[float, float, float]:
        r = self.rect
        return (0.5 * (self.x1 - self.x0), 0.5 * (r.y1 - r.y0), 0.5 * (r.z1 - r.z0))
