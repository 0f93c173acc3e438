"""Side-by-side tables of several policies on one layout, laid out like the paper's Tables 5-10."""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

from torchrl_vaenav.evaluation.metrics import summarise
from torchrl_vaenav.evaluation.records import FlightRecord


def comparison_rows(results: Mapping[str, Sequence[FlightRecord]]) -> tuple[tuple[int, ...], list[dict]]:
    """One row per policy: per-obstacle times avoided and rates, average distance and rate, side hits."""
    orders = {records[0].layout for records in results.values()}
    if len(orders) != 1:
        raise ValueError(f"the policies flew different layouts: {sorted(orders)}")
    order = orders.pop()
    rows = []
    for name, records in results.items():
        s = summarise(records, len(order))
        rows.append({"policy": name, **s})
    return order, rows


def comparison_markdown(results: Mapping[str, Sequence[FlightRecord]], *, title: str) -> str:
    order, rows = comparison_rows(results)
    head = "| policy | " + " | ".join(f"O{i} avoided | O{i} rate" for i in order)
    head += " | average distance (m) | average avoidance rate | side collisions |"
    rule = "|---" * (2 * len(order) + 4) + "|"
    lines = [f"### {title}", "", head, rule]
    for r in rows:
        cells = [f"{t} | {100 * rate:.1f}%" for t, rate in zip(r["times_avoided"], r["avoidance_rates"], strict=True)]
        lines.append(
            f"| {r['policy']} | "
            + " | ".join(cells)
            + f" | {r['average_distance_m']:.1f} | {100 * r['average_avoidance_rate']:.1f}% | {r['side_collisions']} |"
        )
    lines += ["", f"{rows[0]['flights']} flights per policy.", ""]
    return "\n".join(lines)


def write_comparison_csv(results: Mapping[str, Sequence[FlightRecord]], path: str | Path) -> Path:
    order, rows = comparison_rows(results)
    path = Path(path)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            [
                "policy",
                "flights",
                *(f"O{i}_avoided" for i in order),
                *(f"O{i}_rate" for i in order),
                "average_distance_m",
                "average_avoidance_rate",
                "side_collisions",
                "success_rate",
            ]
        )
        for r in rows:
            writer.writerow(
                [
                    r["policy"],
                    r["flights"],
                    *r["times_avoided"],
                    *(f"{x:.4f}" for x in r["avoidance_rates"]),
                    f"{r['average_distance_m']:.3f}",
                    f"{r['average_avoidance_rate']:.4f}",
                    r["side_collisions"],
                    f"{r['success_rate']:.4f}",
                ]
            )
    return path
