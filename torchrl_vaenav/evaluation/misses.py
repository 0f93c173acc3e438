"""Which way the stopped flights missed: each collision with an obstacle, placed against the obstacle's parts.

A flight that hits obstacle ``O`` ends at ``(end_y, end_z)`` in the corridor's cross-section (m; ``y`` across, +y
the camera's left, ``z`` up from the floor), within the UAV's radius of the part it hit. The face of the nearest
part (box or sphere) says which way the flight was off: on a part's top it flew ``too low`` (a wall, a door's sill),
under it ``too high`` (a hanging block, a door's lintel), on its -y face ``too far left`` (it drifted +y into it),
on its +y face ``too far right``. A point off a part by both a ``y`` and a ``z`` margin counts on the larger one;
a point within a part (the collision reported after some overlap) on the face it is nearest.

    >>> from torchrl_vaenav.sim.layouts import make_layout
    >>> door = make_layout("train").obstacles[2]  # O3, the door frame: opening y -0.6..0.6, z 1.4..3.4
    >>> miss_side(door, 0.0, 1.6), miss_side(door, 0.0, 3.2), miss_side(door, 0.45, 2.4), miss_side(door, -0.5, 2.4)
    ('too low', 'too high', 'too far left', 'too far right')
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from torchrl_vaenav.evaluation.records import FlightRecord
from torchrl_vaenav.plan_config import corridor_layout
from torchrl_vaenav.sim.layouts import Layout
from torchrl_vaenav.sim.obstacles import PlacedObstacle

MISS_SIDES = ("too low", "too high", "too far left", "too far right")


def _side(dy: float, dz: float) -> str:
    """The miss of a point off the part it hit by ``(dy, dz)`` (m; positive: on the part's +y side, above it),
    on the axis that dominates."""
    if abs(dz) >= abs(dy):
        return "too low" if dz > 0 else "too high"
    return "too far right" if dy > 0 else "too far left"


def miss_side(obstacle: PlacedObstacle, y: float, z: float) -> str:
    """Which way a flight that hit ``obstacle`` and ended at ``(y, z)`` (m) was off: one of :data:`MISS_SIDES`."""
    if not obstacle.boxes and obstacle.sphere is None:
        raise ValueError(f"obstacle O{obstacle.id} has no part to measure a miss against")
    candidates = []  # (gap to the part, m: negative inside it; which way)
    for box in obstacle.boxes:
        r = box.rect
        gy = r.y0 - y if y < r.y0 else (y - r.y1 if y > r.y1 else 0.0)
        gz = r.z0 - z if z < r.z0 else (z - r.z1 if z > r.z1 else 0.0)
        if gy or gz:  # outside: the face it is off by more
            side = _side(gy if y > r.y1 else -gy, gz if z > r.z1 else -gz)
            candidates.append((float(np.hypot(gy, gz)), side))
        else:  # inside: the nearest face
            depth, side = min(
                (z - r.z0, "too high"), (r.z1 - z, "too low"), (y - r.y0, "too far left"), (r.y1 - y, "too far right")
            )
            candidates.append((-depth, side))
    if obstacle.sphere is not None:
        s = obstacle.sphere
        candidates.append((float(np.hypot(y - s.y, z - s.z)) - s.radius, _side(y - s.y, z - s.z)))
    return min(candidates)[1]


def miss_counts(records: Sequence[FlightRecord], layout: Layout) -> dict[int, dict[str, int]]:
    """For each obstacle id of ``layout``: the flights that reached it (``reached``), the flights it stopped
    (``stopped``: hit it), and those stops by :func:`miss_side`. Flights stopped by a wall, the floor or the
    ceiling, by the step cap, or recorded without an end position count in ``reached`` only.

    Raises:
        ValueError: a record flew another order than ``layout``'s.
    """
    counts = {o.id: dict.fromkeys(("reached", "stopped", *MISS_SIDES), 0) for o in layout.obstacles}
    by_id = {o.id: o for o in layout.obstacles}
    for r in records:
        if tuple(r.layout) != layout.order:
            raise ValueError(
                f"flight {r.seed} flew the order {list(r.layout)}, the layout given is {list(layout.order)}"
            )
        for o in layout.obstacles[: r.obstacles_passed + 1]:
            counts[o.id]["reached"] += 1
        if r.success or r.collided_obstacle <= 0:
            continue
        counts[r.collided_obstacle]["stopped"] += 1
        if r.end_y is not None and r.end_z is not None:
            counts[r.collided_obstacle][miss_side(by_id[r.collided_obstacle], r.end_y, r.end_z)] += 1
    return counts


def pooled_misses(corridors: Iterable[tuple[str, Sequence[FlightRecord]]]) -> dict[int, dict[str, int]]:
    """:func:`miss_counts` summed over ``(stem, records)`` pairs, each corridor rebuilt from its name
    (:func:`~torchrl_vaenav.plan_config.corridor_layout`: ``train``, ``rearranged``, ``random-1001``, ...)."""
    total: dict[int, dict[str, int]] = {}
    for stem, records in corridors:
        for oid, c in miss_counts(records, corridor_layout(stem)).items():
            row = total.setdefault(oid, dict.fromkeys(c, 0))
            for key, n in c.items():
                row[key] += n
    return dict(sorted(total.items()))


def miss_table(counts: Mapping[int, Mapping[str, int]]) -> list[str]:
    """A markdown table of :func:`pooled_misses`: per obstacle, the flights that reached it, the share it
    stopped, and the stops by which way they were off (where the end positions were recorded)."""
    lines = [
        "| obstacle | reached | stopped | stop share | " + " | ".join(MISS_SIDES) + " |",
        "|---|---|---|---|" + "---|" * len(MISS_SIDES),
    ]
    for oid, c in counts.items():
        share = f"{100 * c['stopped'] / c['reached']:.1f}%" if c["reached"] else "-"
        sides = " | ".join(str(c[s]) for s in MISS_SIDES)
        lines.append(f"| O{oid} | {c['reached']} | {c['stopped']} | {share} | {sides} |")
    return lines


def corridor_table(corridors: Iterable[tuple[str, Sequence[FlightRecord]]]) -> list[str]:
    """A markdown table, one row per corridor name of the ``(stem, records)`` pairs (their records pooled): its
    texture style (0: the train corridor's walls, floor and ceiling), its obstacle order with each lateral shift
    (m), the flights and the share that finished."""
    pooled: dict[str, list[FlightRecord]] = {}
    for stem, records in corridors:
        pooled.setdefault(stem, []).extend(records)
    lines = [
        "| corridor | texture style | order (lateral shift, m) | flights | finish share |",
        "|---|---|---|---|---|",
    ]
    for stem, records in pooled.items():
        layout = corridor_layout(stem)
        order = " ".join(f"O{o.id}({o.dy:+.2f})" if o.dy else f"O{o.id}" for o in layout.obstacles)
        done = sum(r.success for r in records)
        lines.append(
            f"| {stem} | {layout.texture_style} | {order} | {len(records)} | {100 * done / len(records):.1f}% |"
        )
    return lines
