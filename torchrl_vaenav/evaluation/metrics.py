"""The paper's metrics (section 4.6, Equation 2) as pure functions of flight records.

With M flights through N obstacles in order, ``t_n`` is the number of flights that avoided the n-th
obstacle (passed it). The avoidance rate of the n-th obstacle is ``R_1 = t_1 / M`` and
``R_n = t_n / t_(n-1)``: the chance of passing an obstacle once it has been reached. Equation 2
averages them, ``R = (t_1 / M + sum_(n=2..N) t_n / t_(n-1)) / N``.

An obstacle that no flight reached (``t_(n-1) = 0``) has rate 0: it was never avoided, and keeping
it in the average (N stays fixed) means a policy cannot raise its average rate by crashing early.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from torchrl_vaenav.evaluation.records import FlightRecord

# a summary's shares and distances: averaged over corridors (each corridor counts once); its counts: summed
CORRIDOR_MEANS = ("success_rate", "average_distance_m", "average_avoidance_rate")
CORRIDOR_SUMS = ("flights", "side_collisions")


def _check(records: Sequence[FlightRecord]) -> None:
    if not records:
        raise ValueError("no flight records: at least one flight is needed")


def times_avoided(records: Sequence[FlightRecord], n_obstacles: int) -> list[int]:
    """``t_n`` for n = 1..N: how many flights passed the n-th obstacle of their layout."""
    _check(records)
    return [sum(r.obstacles_passed >= n for r in records) for n in range(1, n_obstacles + 1)]


def avoidance_rates(records: Sequence[FlightRecord], n_obstacles: int) -> list[float]:
    """``R_n`` for n = 1..N (see the module docstring; 0 for an obstacle never reached)."""
    t = times_avoided(records, n_obstacles)
    reached = [len(records), *t[:-1]]
    return [tn / tp if tp > 0 else 0.0 for tn, tp in zip(t, reached, strict=True)]


def average_avoidance_rate(records: Sequence[FlightRecord], n_obstacles: int) -> float:
    """Equation 2: the mean of the per-obstacle avoidance rates."""
    rates = avoidance_rates(records, n_obstacles)
    return sum(rates) / len(rates)


def average_distance(records: Sequence[FlightRecord]) -> float:
    """Mean distance flown (m)."""
    _check(records)
    return sum(r.distance for r in records) / len(records)


def side_collisions(records: Sequence[FlightRecord]) -> int:
    """Number of flights that ended in a side collision (paper section 4.7, Table 10)."""
    return sum(r.side_collision for r in records)


def success_rate(records: Sequence[FlightRecord]) -> float:
    """Fraction of flights that reached the end of the corridor."""
    _check(records)
    return sum(r.success for r in records) / len(records)


def summarise(records: Sequence[FlightRecord], n_obstacles: int) -> dict:
    """Every metric of one set of flights, as a dict."""
    return {
        "flights": len(records),
        "success_rate": success_rate(records),
        "average_distance_m": average_distance(records),
        "average_avoidance_rate": average_avoidance_rate(records, n_obstacles),
        "side_collisions": side_collisions(records),
        "times_avoided": times_avoided(records, n_obstacles),
        "avoidance_rates": avoidance_rates(records, n_obstacles),
    }


def mean_over_corridors(summaries: Sequence[dict]) -> dict:
    """The :func:`summarise` results of several corridors as one: the finish share, the distance (m) and Equation 2
    averaged over the corridors (each counts once, whatever its flights), the flights and side collisions summed.
    The periodic evaluation over ``eval.layouts`` and the report's held-out random corridors both use it.

    Raises:
        ValueError: no summaries.
    """
    if not summaries:
        raise ValueError("no corridor summaries: at least one corridor is needed")
    out = {k: float(np.mean([s[k] for s in summaries])) for k in CORRIDOR_MEANS}
    out.update({k: sum(s[k] for s in summaries) for k in CORRIDOR_SUMS})
    return out
