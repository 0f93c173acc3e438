"""Markdown flight tables in the layout of the paper's Tables 5-9."""

from __future__ import annotations

from collections.abc import Sequence

from torchrl_vaenav.evaluation.metrics import summarise
from torchrl_vaenav.evaluation.records import FlightRecord


def flight_table(records: Sequence[FlightRecord], *, title: str) -> str:
    """Per obstacle (in layout order): times avoided and avoidance rate; then the averages.

    Flights through different corridors (the ``random`` layout) are counted by position: column ``#n`` is
    the n-th obstacle of each flight, whichever it was.
    """
    order = records[0].layout
    same = all(r.layout == order for r in records)
    s = summarise(records, len(order))
    head = "| | " + " | ".join(f"O{i}" if same else f"#{n}" for n, i in enumerate(order, start=1)) + " |"
    rule = "|---" * (len(order) + 1) + "|"
    times = "| times avoided | " + " | ".join(str(t) for t in s["times_avoided"]) + " |"
    rates = "| avoidance rate | " + " | ".join(f"{100 * r:.1f}%" for r in s["avoidance_rates"]) + " |"
    footer = (
        f"flights {s['flights']} · finish share {100 * s['success_rate']:.1f}% · "
        f"average distance {s['average_distance_m']:.1f} m · "
        f"average avoidance rate (Eq. 2) {100 * s['average_avoidance_rate']:.1f}% · "
        f"side collisions {s['side_collisions']}"
    )
    return "\n".join([f"### {title}", "", head, rule, times, rates, "", footer, ""])


def flight_summary_line(summary: dict, *, title: str) -> str:
    """One line of a :func:`~torchrl_vaenav.evaluation.summarise` result."""
    finished = round(summary["success_rate"] * summary["flights"])
    return (
        f"{title}: finish share {100 * summary['success_rate']:.1f}% ({finished} of {summary['flights']} flights "
        f"pass every obstacle), average distance {summary['average_distance_m']:.1f} m, "
        f"average avoidance rate (Eq. 2) {100 * summary['average_avoidance_rate']:.1f}%, "
        f"side collisions {summary['side_collisions']}"
    )
