"""Seeded test flights of the scripted reference policy in the simulator."""

from __future__ import annotations

from collections.abc import Iterable

from tqdm.auto import tqdm

from torchrl_vaenav.evaluation.records import FlightRecord
from torchrl_vaenav.sim import CorridorSim, ReferencePolicy
from torchrl_vaenav.sim.layouts import LayoutSpec


def fly_reference(
    layout: LayoutSpec,
    seeds: Iterable[int],
    *,
    progress: bool = True,
    **sim_kwargs,
) -> list[FlightRecord]:
    """Fly the reference policy once per seed (the seed sets the start jitter) on ``layout``.

    ``sim_kwargs`` are :class:`~torchrl_vaenav.sim.SimConfig` fields (camera size, control rate, ...).
    """
    seeds = list(seeds)
    sim = CorridorSim(layout=layout, **sim_kwargs)
    policy = ReferencePolicy()
    records = []
    try:
        for seed in tqdm(seeds, desc=f"reference on {sim.layout.name}", disable=not progress, leave=False):
            sim.reset(seed=seed)
            policy.reset()
            while not sim.done:
                sim.step(policy(sim))
            ev = sim.events
            records.append(
                FlightRecord(
                    seed=seed,
                    layout=sim.layout.order,
                    distance=ev.distance,
                    obstacles_passed=ev.obstacles_passed,
                    collided_obstacle=ev.collided_obstacle,
                    side_collision=ev.side_collision,
                    steps=sim.steps,
                    success=ev.success,
                )
            )
    finally:
        sim.close()
    return records
