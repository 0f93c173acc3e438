"""Side-by-side tables of several policies on one layout, laid out like the paper's Tables 5-10."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path

from torchrl_vaenav.checkpoint import write_text_atomic
from torchrl_vaenav.evaluation.metrics import summarise
from torchrl_vaenav.evaluation.records import FlightRecord
from torchrl_vaenav.evaluation.stats import flight_intervals


def comparison_rows(results: Mapping[str, Sequence[FlightRecord]]) -> tuple[tuple[int, ...], list[dict]]:
    """One row per policy: per-obstacle times avoided and rates, average distance and rate (with 95%
    bootstrap intervals over flights, :func:`~.stats.flight_intervals`), collisions and side collisions."""
    orders = {records[0].layout for records in results.values()}
    if len(orders) != 1:
        raise ValueError(f"the policies flew different layouts: {sorted(orders)}")
    order = orders.pop()
    rows = []
    for name, records in results.items():
        s = summarise(records, len(order))
        ci = flight_intervals(records, len(order))
        collisions = sum(r.collided_obstacle != -1 for r in records)
        rows.append({"policy": name, **s, "intervals": ci, "collisions": collisions})
    return order, rows


def comparison_markdown(results: Mapping[str, Sequence[FlightRecord]], *, title: str) -> str:
    order, rows = comparison_rows(results)
    head = "| policy | " + " | ".join(f"O{i} avoided | O{i} rate" for i in order)
    head += " | finish share [95% CI] | average distance (m) [95% CI] | average avoidance rate (Eq. 2) [95% CI] |"
    rule = "|---" * (2 * len(order) + 4) + "|"
    lines = [f"### {title}", "", head, rule]
    for r in rows:
        cells = [f"{t} | {100 * rate:.1f}%" for t, rate in zip(r["times_avoided"], r["avoidance_rates"], strict=True)]
        ci = r["intervals"]
        lines.append(
            f"| {r['policy']} | "
            + " | ".join(cells)
            + f" | {ci['success_rate'].format(100, unit='%')} | {ci['average_distance_m'].format()}"
            + f" | {ci['average_avoidance_rate'].format(100, unit='%')} |"
        )
    lines += [
        "",
        f"{rows[0]['flights']} flights per policy; finish share: flights that pass every obstacle; intervals: 95% "
        "stratified bootstrap over flights (rliable).",
        "",
        f"#### Side collisions, {title} (Table 10)",
        "",
        "| policy | collisions | side collisions | share of collisions | side collisions per 100 flights [95% CI] |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        share = f"{100 * r['side_collisions'] / r['collisions']:.0f}%" if r["collisions"] else "-"
        rate = r["intervals"]["side_collision_rate"].format(100, digits=0)
        lines.append(f"| {r['policy']} | {r['collisions']} | {r['side_collisions']} | {share} | {rate} |")
    lines.append("")
    return "\n".join(lines)


def write_comparison_csv(results: Mapping[str, Sequence[FlightRecord]], path: str | Path) -> Path:
    """Write the comparison rows as CSV, atomically (:func:`~torchrl_vaenav.checkpoint.write_text_atomic`)."""
    order, rows = comparison_rows(results)
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(
        [
            "policy",
            "flights",
            *(f"O{i}_avoided" for i in order),
            *(f"O{i}_rate" for i in order),
            "average_distance_m",
            "average_distance_low",
            "average_distance_high",
            "average_avoidance_rate",
            "average_avoidance_rate_low",
            "average_avoidance_rate_high",
            "collisions",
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
                f"{r['intervals']['average_distance_m'].low:.3f}",
                f"{r['intervals']['average_distance_m'].high:.3f}",
                f"{r['average_avoidance_rate']:.4f}",
                f"{r['intervals']['average_avoidance_rate'].low:.4f}",
                f"{r['intervals']['average_avoidance_rate'].high:.4f}",
                r["collisions"],
                r["side_collisions"],
                f"{r['success_rate']:.4f}",
            ]
        )
    return write_text_atomic(path, buffer.getvalue())
