"""The obstacle library: nine distinct shapes, as data.

Each obstacle is a set of boxes (cross-sections in the corridor's (y, z) plane, extruded over the
obstacle's thickness in x), optionally a sphere, and the free passages a UAV can fly through. The
passages are what the scripted reference policy steers to and what the documented margins are
computed from: ``margin = passage.half_size - uav_radius`` for the widest passage.

======  ===================  =====================================================  ==============
id      name                 shape                                                  way past
======  ===================  =====================================================  ==============
O1      pillar               floor-to-ceiling pillar, 1.2 m wide, centred           left or right
O2      left half wall       full-height wall from the left wall to y = -0.2        right
O3      door frame           wall with a 1.2 m x 2.0 m opening, centred, 0.5 m deep  through
O4      beam                 full-width horizontal beam at z 2.0-3.0 m             over or under
O5      right low wall       3.2 m high wall from the right wall to y = 0.3         left or over
O6      low wall             full-width wall 2.9 m high                             over
O7      specular sphere      polished sphere, radius 1.0 m, centred                 any side
O8      hanging block        2.8 m wide block hanging from the ceiling to z = 1.7    under or sides
O9      off-centre door      wall with a 1.2 m x 1.8 m opening at y 0.5-1.7 m       through
======  ===================  =====================================================  ==============

O3 and O9 are door frames 0.5 m deep: while the UAV is inside one, the frame's inner sides are beside
it, outside the camera's 90-degree view (the blind spot of the paper's section 4.6).
"""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_vaenav.sim.geometry import CORRIDOR_HEIGHT as H
from torchrl_vaenav.sim.geometry import HALF_WIDTH as W
from torchrl_vaenav.sim.geometry import Box, Rect

DEFAULT_THICKNESS = 0.4  # m along x


@dataclass(frozen=True)
class Sphere:
    """A sphere, centred ``(dx, y, z)`` relative to the obstacle centre ``x`` (m)."""

    y: float
    z: float
    radius: float


@dataclass(frozen=True)
class ObstacleSpec:
    """One shape of the library, placed at ``x = 0``.

    Args:
        id: 1..9.
        name: short human name.
        parts: box cross-sections (m).
        passages: free rectangles across the whole obstacle thickness (m).
        thickness: extent along x (m).
        sphere: an optional sphere part.
        colour: RGBA in [0, 1] for the fixed layouts.
        specular: a smooth, highly specular surface.
    """

    id: int
    name: str
    parts: tuple[Rect, ...]
    passages: tuple[Rect, ...]
    thickness: float = DEFAULT_THICKNESS
    sphere: Sphere | None = None
    colour: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)
    specular: bool = False


def _door(y0: float, y1: float, z0: float, z1: float) -> tuple[Rect, ...]:
    """A full wall across the corridor with a rectangular opening (m)."""
    return (
        Rect(y1, W, 0.0, H),  # left of the opening
        Rect(-W, y0, 0.0, H),  # right of the opening
        Rect(y0, y1, z1, H),  # lintel
        Rect(y0, y1, 0.0, z0),  # sill
    )


OBSTACLES: dict[int, ObstacleSpec] = {
    spec.id: spec
    for spec in (
        ObstacleSpec(
            1,
            "pillar",
            parts=(Rect(-0.6, 0.6, 0.0, H),),
            passages=(Rect(0.6, W, 0.0, H), Rect(-W, -0.6, 0.0, H)),
            colour=(0.80, 0.30, 0.25, 1.0),
        ),
        ObstacleSpec(
            2,
            "left half wall",
            parts=(Rect(-0.2, W, 0.0, H),),
            passages=(Rect(-W, -0.2, 0.0, H),),
            colour=(0.25, 0.55, 0.80, 1.0),
        ),
        ObstacleSpec(
            3,
            "door frame",
            parts=_door(-0.6, 0.6, 1.4, 3.4),
            passages=(Rect(-0.6, 0.6, 1.4, 3.4),),
            thickness=0.5,
            colour=(0.55, 0.40, 0.25, 1.0),
        ),
        ObstacleSpec(
            4,
            "beam",
            parts=(Rect(-W, W, 2.0, 3.0),),
            passages=(Rect(-W, W, 0.0, 2.0), Rect(-W, W, 3.0, H)),
            colour=(0.85, 0.70, 0.20, 1.0),
        ),
        ObstacleSpec(
            5,
            "right low wall",
            parts=(Rect(-W, 0.3, 0.0, 3.2),),
            passages=(Rect(0.3, W, 0.0, H), Rect(-W, W, 3.2, H)),
            colour=(0.35, 0.70, 0.35, 1.0),
        ),
        ObstacleSpec(
            6,
            "low wall",
            parts=(Rect(-W, W, 0.0, 2.9),),
            passages=(Rect(-W, W, 2.9, H),),
            colour=(0.60, 0.35, 0.70, 1.0),
        ),
        ObstacleSpec(
            7,
            "specular sphere",
            parts=(),
            passages=(
                Rect(1.0, W, 0.0, H),
                Rect(-W, -1.0, 0.0, H),
                Rect(-W, W, 3.5, H),
                Rect(-W, W, 0.0, 1.5),
            ),
            thickness=2.0,
            sphere=Sphere(0.0, 2.5, 1.0),
            colour=(0.75, 0.75, 0.78, 1.0),
            specular=True,
        ),
        ObstacleSpec(
            8,
            "hanging block",
            parts=(Rect(-1.4, 1.4, 1.7, H),),
            passages=(Rect(-W, W, 0.0, 1.7), Rect(1.4, W, 0.0, H), Rect(-W, -1.4, 0.0, H)),
            thickness=0.8,
            colour=(0.30, 0.65, 0.70, 1.0),
        ),
        ObstacleSpec(
            9,
            "off-centre door",
            parts=_door(0.5, 1.7, 2.0, 3.8),
            passages=(Rect(0.5, 1.7, 2.0, 3.8),),
            thickness=0.5,
            colour=(0.70, 0.45, 0.45, 1.0),
        ),
    )
}


@dataclass(frozen=True)
class PlacedObstacle:
    """An obstacle placed in the corridor: absolute boxes, sphere and passages (m)."""

    id: int
    slot: int
    x: float
    spec: ObstacleSpec
    boxes: tuple[Box, ...]
    passages: tuple[Rect, ...]
    sphere: Sphere | None
    colour: tuple[float, float, float, float]
    dy: float = 0.0

    @property
    def x0(self) -> float:
        return self.x - 0.5 * self.spec.thickness

    @property
    def x1(self) -> float:
        return self.x + 0.5 * self.spec.thickness

    def margin(self, uav_radius: float) -> float:
        """Clearance (m) of a UAV of ``uav_radius`` flying the centre of the widest passage."""
        return max(p.half_size for p in self.passages) - uav_radius


def place(
    spec: ObstacleSpec,
    *,
    slot: int,
    x: float,
    dy: float = 0.0,
    colour: tuple[float, float, float, float] | None = None,
) -> PlacedObstacle:
    """Place ``spec`` with its centre at ``x`` and its structure shifted by ``dy`` in y (m).

    Edges on a corridor wall stay on the wall, so a half wall stays anchored while its free edge moves.
    """
    half = 0.5 * spec.thickness
    boxes = tuple(Box(r, x - half, x + half) for r in (p.shifted(dy) for p in spec.parts) if not r.is_empty())
    passages = tuple(r for r in (p.shifted(dy) for p in spec.passages) if not r.is_empty())
    sphere = None if spec.sphere is None else Sphere(spec.sphere.y + dy, spec.sphere.z, spec.sphere.radius)
    return PlacedObstacle(
        id=spec.id,
        slot=slot,
        x=x,
        spec=spec,
        boxes=boxes,
        passages=passages,
        sphere=sphere,
        colour=spec.colour if colour is None else colour,
        dy=dy,
    )
