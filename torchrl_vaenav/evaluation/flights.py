"""Seeded test flights: of any controller in the bare simulator, and of a TorchRL policy in its env."""

from __future__ import annotations

from collections.abc import Iterable

from tqdm.auto import tqdm

from torchrl_vaenav.evaluation.records import FlightRecord
from torchrl_vaenav.sim import CorridorSim, ReferencePolicy
from torchrl_vaenav.sim.layouts import LayoutSpec


def fly_controller(
    controller,
    layout: LayoutSpec,
    seeds: Iterable[int],
    *,
    progress: bool = True,
    desc: str = "flights",
    **sim_kwargs,
) -> list[FlightRecord]:
    """Fly ``controller`` once per seed (the seed sets the start jitter) on ``layout``, in the bare simulator.

    ``controller(sim, observation) -> action`` is called every control step; ``controller.reset()``, when
    it exists, at every flight's start. ``sim_kwargs`` are :class:`~torchrl_vaenav.sim.SimConfig` fields.
    """
    seeds = list(seeds)
    sim = CorridorSim(layout=layout, **sim_kwargs)
    records = []
    try:
        for seed in tqdm(seeds, desc=desc, disable=not progress, leave=False):
            obs = sim.reset(seed=seed)
            if hasattr(controller, "reset"):
                controller.reset()
            while not sim.done:
                obs = sim.step(controller(sim, obs))[0]
            ev = sim.events
            end = sim.position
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
                    end_y=float(end[1]),
                    end_z=float(end[2]),
                )
            )
    finally:
        sim.close()
    return records


class _Scripted:
    """The reference policy as a controller: it reads the simulator's true state, not the observation."""

    def __init__(self) -> None:
        self.policy = ReferencePolicy()

    def reset(self) -> None:
        self.policy.reset()

    def __call__(self, sim: CorridorSim, obs) -> object:
        return self.policy(sim)


def fly_reference(layout: LayoutSpec, seeds: Iterable[int], *, progress: bool = True, **sim_kwargs):
    """Fly the scripted reference policy once per seed on ``layout`` (see :func:`fly_controller`)."""
    name = layout if isinstance(layout, str) else "-".join(map(str, layout))
    return fly_controller(_Scripted(), layout, seeds, progress=progress, desc=f"reference on {name}", **sim_kwargs)


def fly_policy(env, policy, seeds: Iterable[int], *, progress: bool = True, desc: str = "test flights"):
    """Fly a TorchRL ``policy`` once per seed on ``env`` (a ``CorridorEnv``, possibly transformed).

    Each flight reseeds the env (the seed sets the start jitter, as for :func:`fly_reference`) and runs
    deterministically (``ExplorationType.DETERMINISTIC``) until the episode ends.
    """
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_vaenav import keys

    base = env.base_env if hasattr(env, "base_env") else env
    cap = base.config.step_cap
    records = []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for seed in tqdm(list(seeds), desc=desc, disable=not progress, leave=False):
            env.set_seed(seed)
            # a policy on a GPU gets each step's data moved to it and back
            rollout = env.rollout(cap, policy, break_when_any_done=True, auto_cast_to_device=True)
            last = rollout[-1]["next"]
            end = base.sim.position  # the rollout stops at the episode's end, so the simulator is still there
            records.append(
                FlightRecord(
                    seed=seed,
                    layout=base.sim.layout.order,
                    distance=float(last[keys.DISTANCE].item()),
                    obstacles_passed=int(last[keys.OBSTACLES_PASSED].item()),
                    collided_obstacle=int(last[keys.COLLIDED_OBSTACLE].item()),
                    side_collision=bool(last[keys.SIDE_COLLISION].item()),
                    steps=rollout.shape[0],
                    success=bool(last[keys.SUCCESS].item()),
                    end_y=float(end[1]),
                    end_z=float(end[2]),
                )
            )
    return records
