"""Confidence intervals: over the flights of one policy, and over the seeds of one model (``rliable``).

Every interval is a stratified bootstrap from ``rliable`` (percentile method, 95%). Over flights, the
flights are resampled and the metric recomputed on each resample: Equation 2 is a function of the
obstacles-passed counts of the flights (``t_n`` = flights that passed n or more), so it is recomputed
exactly, not averaged. Over seeds, each seed contributes one number per metric (its evaluation), and
the aggregate is the interquartile mean (IQM, 25% trimmed mean) and the plain mean, as recommended
by Agarwal et al. (2021) for few-seed RL results. One seed gives a point and no interval.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from torchrl_vaenav.evaluation.records import FlightRecord

CONFIDENCE = 0.95


@dataclass(frozen=True)
class Interval:
    """A point estimate and its 95% interval (``low == high == point`` when there is no spread to sample)."""

    point: float
    low: float
    high: float

    def format(self, scale: float = 1.0, digits: int = 1, unit: str = "") -> str:
        p, lo, hi = (scale * v for v in (self.point, self.low, self.high))
        return f"{p:.{digits}f}{unit} [{lo:.{digits}f}, {hi:.{digits}f}]"


def equation_2(passed: np.ndarray, n_obstacles: int) -> float:
    """Equation 2 from the obstacles-passed count of every flight (see :mod:`.metrics`)."""
    passed = np.asarray(passed).reshape(-1)
    t = np.array([(passed >= n).sum() for n in range(1, n_obstacles + 1)], dtype=float)
    reached = np.concatenate([[passed.size], t[:-1]])
    rates = np.divide(t, reached, out=np.zeros_like(t), where=reached > 0)
    return float(rates.mean())


def _bootstrap(values: np.ndarray, func: Callable[[np.ndarray], float], reps: int, seed: int) -> Interval:
    from rliable import library as rly  # rliable imports scipy and pandas: only when an interval is computed

    matrix = np.asarray(values, dtype=float).reshape(-1, 1)  # runs x tasks, one task
    if matrix.shape[0] < 2 or np.all(matrix == matrix[0]):
        point = func(matrix)
        return Interval(point, point, point)
    # rliable's StratifiedBootstrap draws its resamples from numpy's global RNG and ignores random_state:
    # seed the global RNG for the call (and put its state back) so that an interval is reproducible
    state = np.random.get_state()  # noqa: NPY002 (rliable reads the global RNG)
    np.random.seed(seed)  # noqa: NPY002
    try:
        with warnings.catch_warnings():  # arch (under rliable) warns that RandomState is deprecated
            warnings.simplefilter("ignore", FutureWarning)
            points, intervals = rly.get_interval_estimates(
                {"x": matrix},
                lambda x: np.array([func(x)]),
                reps=reps,
                confidence_interval_size=CONFIDENCE,
                random_state=np.random.RandomState(seed),
            )
    finally:
        np.random.set_state(state)  # noqa: NPY002
    return Interval(float(points["x"][0]), float(intervals["x"][0, 0]), float(intervals["x"][1, 0]))


def flight_intervals(
    records: Sequence[FlightRecord], n_obstacles: int, *, reps: int = 2000, seed: int = 0
) -> dict[str, Interval]:
    """95% bootstrap intervals over flights: average distance, Equation 2, success and side-collision rates."""
    if not records:
        raise ValueError("no flight records: at least one flight is needed")
    if reps < 1:
        raise ValueError(f"reps must be at least 1, got {reps}")
    distance = np.array([r.distance for r in records])
    passed = np.array([r.obstacles_passed for r in records])
    success = np.array([float(r.success) for r in records])
    side = np.array([float(r.side_collision) for r in records])
    return {
        "average_distance_m": _bootstrap(distance, lambda x: float(x.mean()), reps, seed),
        "average_avoidance_rate": _bootstrap(passed, lambda x: equation_2(x, n_obstacles), reps, seed),
        "success_rate": _bootstrap(success, lambda x: float(x.mean()), reps, seed),
        "side_collision_rate": _bootstrap(side, lambda x: float(x.mean()), reps, seed),
    }


@dataclass(frozen=True)
class SeedAggregate:
    """One metric of one model over its seeds."""

    seeds: int
    values: tuple[float, ...]
    iqm: Interval
    mean: Interval


def seed_aggregate(values: Sequence[float], *, reps: int = 5000, seed: int = 0) -> SeedAggregate:
    """IQM and mean over seeds with rliable's stratified bootstrap 95% intervals (the same values give the same
    aggregate, computed once: a report asks for each several times)."""
    values = tuple(float(v) for v in values)
    if not values:
        raise ValueError("no seeds: at least one value is needed")
    if not all(np.isfinite(values)):
        raise ValueError(f"seed values must be finite, got {list(values)}")
    return _seed_aggregate(values, reps, seed)


@functools.lru_cache(maxsize=4096)
def _seed_aggregate(values: tuple[float, ...], reps: int, seed: int) -> SeedAggregate:
    from rliable import metrics as rly_metrics

    values = np.asarray(values, dtype=float)
    iqm = _bootstrap(values, lambda x: float(rly_metrics.aggregate_iqm(x)), reps, seed)
    mean = _bootstrap(values, lambda x: float(rly_metrics.aggregate_mean(x)), reps, seed)
    return SeedAggregate(int(values.size), tuple(values.tolist()), iqm, mean)


def seed_aggregates(
    per_seed: Mapping[str, Sequence[Mapping[str, float]]], metrics: Sequence[str], **kwargs
) -> dict[str, dict[str, SeedAggregate]]:
    """``{model: [summary of seed 0, summary of seed 1, ...]}`` -> ``{model: {metric: SeedAggregate}}``."""
    out = {}
    for model, summaries in per_seed.items():
        missing = [m for m in metrics if any(m not in s for s in summaries)]
        if missing:
            raise KeyError(f"{model}: a seed's summary lacks {missing}")
        out[model] = {m: seed_aggregate([s[m] for s in summaries], **kwargs) for m in metrics}
    return out
