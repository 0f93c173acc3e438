"""A scripted reference policy that flies from privileged knowledge of the obstacle geometry.

It never looks at the camera. For the next obstacle not yet cleared it picks, once, an aim point in
one of the obstacle's free passages (the passage shrunk by the UAV radius plus half the remaining
clearance), choosing the one nearest to the UAV with a small pull towards the corridor's centre, and
steers there with a saturated proportional law on the velocity command. It shows that the world is
solvable and is the upper-bound row of every results table.
"""

from __future__ import annotations

import numpy as np

from torchrl_vaenav.sim.geometry import CORRIDOR_HEIGHT, Rect
from torchrl_vaenav.sim.simulator import CorridorSim

GAIN = 2.5  # 1/s: commanded speed per metre of error
CENTRE_PULL = 0.3  # weight of the distance to the corridor's centre when choosing a passage


def _aim(passage: Rect, yz: np.ndarray, radius: float) -> np.ndarray:
    m = radius + 0.5 * max(passage.half_size - radius, 0.0)
    lo = np.array([passage.y0 + m, passage.z0 + m])
    hi = np.array([passage.y1 - m, passage.z1 - m])
    return np.clip(yz, lo, np.maximum(lo, hi))


class ReferencePolicy:
    """``policy(sim) -> action``: the scripted pilot for one :class:`CorridorSim`.

    Examples:
        >>> sim = CorridorSim(width=32, height=16, seed=1)
        >>> policy = ReferencePolicy()
        >>> _ = sim.reset()
        >>> while not sim.done:
        ...     _ = sim.step(policy(sim))
        >>> sim.events.success
        True
        >>> sim.close()
    """

    def __init__(self) -> None:
        self._slot: int | None = None
        self._target: np.ndarray | None = None

    def reset(self) -> None:
        self._slot, self._target = None, None

    def __call__(self, sim: CorridorSim) -> np.ndarray:
        cfg = sim.config
        pos = sim.position
        yz = pos[1:]
        if sim.steps == 0:
            self.reset()
        upcoming = [o for o in sim.layout.obstacles if o.x1 + cfg.uav_radius >= pos[0]]
        if not upcoming:
            target = yz if self._target is None else self._target
        else:
            obstacle = upcoming[0]
            if obstacle.slot != self._slot:
                centre = np.array([0.0, 0.5 * CORRIDOR_HEIGHT])
                aims = [_aim(pa, yz, cfg.uav_radius) for pa in obstacle.passages]
                costs = [np.linalg.norm(a - yz) + CENTRE_PULL * np.linalg.norm(a - centre) for a in aims]
                self._slot, self._target = obstacle.slot, aims[int(np.argmin(costs))]
            target = self._target
        command = GAIN * (target - yz) / cfg.max_speed
        return np.clip(command, -1.0, 1.0).astype(np.float32)
