"""Layouts: which obstacle stands in which slot, how it is shifted and how it looks.

``train``       the paper's training order 1..9, centred, fixed colours and textures.
``rearranged``  the paper's test order 7-5-8-9-2-1-6-4-3 (section 4.6), otherwise as ``train``.
``random``      a seeded order, lateral offsets (up to ``MAX_OFFSET`` m), obstacle colours and the
                corridor's textures: for randomised training and held-out tests.
``shuffled``    a seeded order only: obstacles centred, with their colours and the corridor's textures
                as in ``train`` (randomised order with a fixed appearance).
a list of ids   any explicit order of distinct ids in 1..9, e.g. ``[3]`` or ``"7-5-8"``.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from torchrl_vaenav.sim.geometry import MAX_OBSTACLES, obstacle_x
from torchrl_vaenav.sim.obstacles import OBSTACLES, PlacedObstacle, place

TRAIN_ORDER = (1, 2, 3, 4, 5, 6, 7, 8, 9)
REARRANGED_ORDER = (7, 5, 8, 9, 2, 1, 6, 4, 3)
NAMED_LAYOUTS = ("train", "rearranged", "random", "shuffled")
DRAWN_LAYOUTS = ("random", "shuffled")  # drawn from a generator: once from a layout seed, or at every reset
MAX_OFFSET = 0.4  # m, largest lateral shift of an obstacle in a random layout
N_TEXTURE_STYLES = 4

LayoutSpec = str | Sequence[int]


@dataclass(frozen=True)
class Layout:
    """A concrete corridor: placed obstacles and the texture style of walls, floor and ceiling."""

    name: str
    obstacles: tuple[PlacedObstacle, ...]
    texture_style: int = 0

    @property
    def order(self) -> tuple[int, ...]:
        return tuple(o.id for o in self.obstacles)


def parse_order(spec: LayoutSpec) -> tuple[int, ...] | str:
    """Validate a layout spec: a named layout (returned as is) or an order of obstacle ids.

    Raises:
        ValueError: unknown names, ids outside 1..9, repeated ids or an empty order.
    """
    accepted = (
        f"accepted: one of {list(NAMED_LAYOUTS)}, or distinct obstacle ids in 1..{MAX_OBSTACLES} "
        "as a list or a dash-separated string such as '7-5-8'"
    )
    if isinstance(spec, str):
        if spec in NAMED_LAYOUTS:
            return spec
        parts = spec.split("-")
        if not all(re.fullmatch(r"\s*[0-9]+\s*", p) for p in parts):  # ASCII digits: int() takes others
            raise ValueError(f"unknown layout {spec!r}; {accepted}")
        spec = [int(p) for p in parts]
    try:
        ids = [int(i) for i in spec]
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"layout {spec!r} is not a name or a sequence of ids; {accepted}") from None
    if any(isinstance(i, bool) or int(i) != i for i in spec):
        raise ValueError(f"layout {spec!r} holds non-integer ids; {accepted}")
    if not ids:
        raise ValueError(f"layout is empty; {accepted}")
    bad = [i for i in ids if not 1 <= i <= MAX_OBSTACLES]
    if bad:
        raise ValueError(f"layout {list(ids)} has ids outside 1..{MAX_OBSTACLES}: {bad}; {accepted}")
    if len(set(ids)) != len(ids):
        repeated = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"layout {list(ids)} repeats ids {repeated}; {accepted}")
    return tuple(ids)


def make_layout(spec: LayoutSpec, rng: np.random.Generator | None = None) -> Layout:
    """Build a layout. ``random`` and ``shuffled`` draw from ``rng`` (required for them)."""
    parsed = parse_order(spec)
    if parsed in DRAWN_LAYOUTS and rng is None:
        raise ValueError(f"the {parsed!r} layout needs a numpy Generator to draw from")
    if parsed == "shuffled":
        order = tuple(int(i) for i in rng.permutation(np.arange(1, MAX_OBSTACLES + 1)))
        return Layout("shuffled", tuple(place(OBSTACLES[i], slot=s, x=obstacle_x(s)) for s, i in enumerate(order)))
    if parsed == "random":
        if rng is None:
            raise ValueError("the 'random' layout needs a numpy Generator to draw from")
        order = tuple(int(i) for i in rng.permutation(np.arange(1, MAX_OBSTACLES + 1)))
        obstacles = []
        for slot, i in enumerate(order):
            dy = float(rng.uniform(-MAX_OFFSET, MAX_OFFSET))
            colour = (*(float(c) for c in rng.uniform(0.15, 0.95, size=3)), 1.0)
            obstacles.append(place(OBSTACLES[i], slot=slot, x=obstacle_x(slot), dy=dy, colour=colour))
        style = int(rng.integers(N_TEXTURE_STYLES))
        return Layout("random", tuple(obstacles), texture_style=style)
    if parsed == "train":
        order, name = TRAIN_ORDER, "train"
    elif parsed == "rearranged":
        order, name = REARRANGED_ORDER, "rearranged"
    else:
        order, name = parsed, "-".join(str(i) for i in parsed)
    obstacles = tuple(place(OBSTACLES[i], slot=s, x=obstacle_x(s)) for s, i in enumerate(order))
    return Layout(name, obstacles)
