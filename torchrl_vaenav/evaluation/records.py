"""Per-flight records: what one test flight did, as plain data."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass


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
        end_y, end_z: where the flight ended in the corridor's cross-section (m; y across, 0 on the centre
            line, z up from the floor), or None in records written before they were kept.
    """

    seed: int
    layout: tuple[int, ...]
    distance: float
    obstacles_passed: int
    collided_obstacle: int
    side_collision: bool
    steps: int
    success: bool
    end_y: float | None = None
    end_z: float | None = None


_FIELDS = {
    "seed": int,
    "layout": list,
    "distance": float,
    "obstacles_passed": int,
    "collided_obstacle": int,
    "side_collision": bool,
    "steps": int,
    "success": bool,
}
_OPTIONAL = {"end_y": float, "end_z": float}  # may be absent or null


def _is(value, kind) -> bool:
    if kind is bool:
        return isinstance(value, bool)
    if isinstance(value, bool):
        return False
    if kind is float:
        return isinstance(value, (int, float))
    if kind is list:
        return isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    return isinstance(value, kind)


def records_to_json(results: dict[str, list[FlightRecord]]) -> str:
    """``{policy: [records]}`` as JSON (plain lists and numbers; a NaN or an infinity, which JSON has not, raises
    ValueError)."""
    return json.dumps(
        {name: [asdict(r) for r in records] for name, records in results.items()}, indent=1, allow_nan=False
    )


def records_from_json(text: str, *, source: str = "records") -> dict[str, list[FlightRecord]]:
    """The inverse of :func:`records_to_json`, checking every field.

    Raises:
        ValueError: not JSON, or a record with a missing, extra or wrongly typed field.
    """
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{source} is not JSON: {err}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected {{policy: [records]}}, got {type(data).__name__}")
    out = {}
    for name, rows in data.items():
        if not isinstance(rows, list):
            raise ValueError(f"{source}: {name!r} should hold a list of records")
        records = []
        for i, row in enumerate(rows):
            if not isinstance(row, dict) or not set(_FIELDS) <= set(row) <= set(_FIELDS) | set(_OPTIONAL):
                got = sorted(row) if isinstance(row, dict) else type(row).__name__
                raise ValueError(
                    f"{source}: {name!r} record {i} has fields {got}, expected {sorted(_FIELDS)}"
                    f" and optionally {sorted(_OPTIONAL)}"
                )
            for field, kind in _FIELDS.items():
                value = row[field]
                if not _is(value, kind):
                    raise ValueError(f"{source}: {name!r} record {i}: {field}={value!r} is not {kind.__name__}")
            for field, kind in _OPTIONAL.items():
                value = row.get(field)
                if value is not None and not _is(value, kind):
                    raise ValueError(f"{source}: {name!r} record {i}: {field}={value!r} is not {kind.__name__} or null")
            ends = {f: None if row.get(f) is None else float(row[f]) for f in _OPTIONAL}
            fields = {f: row[f] for f in _FIELDS} | {"layout": tuple(row["layout"]), "distance": float(row["distance"])}
            records.append(FlightRecord(**fields, **ends))
        out[name] = records
    return out
