"""``CorridorEnv``: the corridor simulator as a TorchRL ``EnvBase``."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_vaenav import keys
from torchrl_vaenav.sim import CorridorSim, SimConfig
from torchrl_vaenav.sim.geometry import MAX_OBSTACLES
from torchrl_vaenav.sim.simulator import Events, Observation

_BOOL_EVENTS = (keys.COLLISION, keys.SIDE_COLLISION, keys.SUCCESS, keys.ACTION_CLIPPED)


def _flag() -> Categorical:
    return Categorical(2, shape=(1,), dtype=torch.bool)


class CorridorEnv(EnvBase):
    """The UAV corridor of the paper (section 4.2) as a TorchRL environment.

    Observation (all at the root, and under ``"next"`` after a step):

    - ``pixels``: ``[3, H, W]`` uint8 RGB, channels first.
    - ``depth``: ``[1, H, W]`` float32, metric depth divided by the far plane, in [0, 1].
    - ``imu``: ``[10]`` float32, velocity (m/s), acceleration (m/s^2), quaternion ``(w, x, y, z)``.
    - events: ``distance`` ``[1]`` float32 (m), ``obstacles_passed`` ``[1]`` int64, ``collision``,
      ``side_collision``, ``success``, ``action_clipped`` ``[1]`` bool, ``collided_obstacle`` ``[1]``
      int64 (1..9, 0 for walls/floor/ceiling, -1 for none).

    Action: ``[2]`` float32 ``(vy, vz)`` in [-1, 1], scaled by ``max_speed`` (m/s). Finite values
    outside the box are clipped and counted (``action_clipped``, :attr:`clipped_actions`); NaN, inf,
    a wrong shape, a non-float dtype or a step input without ``action`` raise ``ValueError``.

    Reward: +0.2 per step without collision, -2.0 on a collision, which terminates the episode, as
    does reaching the end of the corridor; the step cap truncates.

    Args:
        config: a :class:`~torchrl_vaenav.sim.SimConfig`; keyword ``overrides`` replace its fields
            (``layout``, ``width``, ``height``, ``hfov_deg``, ``control_hz``, ``imu_noise``, ...).
        seed: seed of the simulator's generator; ``set_seed`` reseeds it.
        device (torch.device | str): where the output tensors live.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = CorridorEnv(width=32, height=16, seed=0)
        >>> check_env_specs(env)
        >>> env.rollout(3)["next", "pixels"].shape
        torch.Size([3, 3, 16, 32])
    """

    def __init__(self, config: SimConfig | None = None, *, seed: int | None = None, device="cpu", **overrides):
        super().__init__(device=device, batch_size=torch.Size([]))
        self.sim = CorridorSim(config, seed=seed, **overrides)
        cfg = self.sim.config
        h, w = cfg.height, cfg.width
        self.observation_spec = Composite(
            {
                keys.PIXELS: Bounded(0, 255, shape=(3, h, w), dtype=torch.uint8),
                keys.DEPTH: Bounded(0.0, 1.0, shape=(1, h, w), dtype=torch.float32),
                keys.IMU: Unbounded(shape=(10,), dtype=torch.float32),
                keys.DISTANCE: Unbounded(shape=(1,), dtype=torch.float32),
                keys.OBSTACLES_PASSED: Bounded(0, MAX_OBSTACLES, shape=(1,), dtype=torch.int64),
                keys.COLLIDED_OBSTACLE: Bounded(-1, MAX_OBSTACLES, shape=(1,), dtype=torch.int64),
                **{k: _flag() for k in _BOOL_EVENTS},
            },
            device=self.device,
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(2,), dtype=torch.float32, device=self.device)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32, device=self.device)
        self.full_done_spec = Composite(done=_flag(), terminated=_flag(), truncated=_flag(), device=self.device)

    @property
    def config(self) -> SimConfig:
        return self.sim.config

    @property
    def clipped_actions(self) -> int:
        """Steps whose action was clipped into [-1, 1] since this env was built."""
        return self.sim.clipped_actions

    def _observation(self, obs: Observation, events: Events) -> dict:
        far = self.sim.config.far
        return {
            keys.PIXELS: torch.from_numpy(np.ascontiguousarray(obs.pixels.transpose(2, 0, 1))),
            keys.DEPTH: torch.from_numpy(obs.depth / far).unsqueeze(0),
            keys.IMU: torch.from_numpy(obs.imu),
            keys.DISTANCE: torch.tensor([events.distance], dtype=torch.float32),
            keys.OBSTACLES_PASSED: torch.tensor([events.obstacles_passed]),
            keys.COLLIDED_OBSTACLE: torch.tensor([events.collided_obstacle]),
            keys.COLLISION: torch.tensor([events.collision]),
            keys.SIDE_COLLISION: torch.tensor([events.side_collision]),
            keys.SUCCESS: torch.tensor([events.success]),
            keys.ACTION_CLIPPED: torch.tensor([events.action_clipped]),
        }

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        obs = self.sim.reset()
        false = torch.zeros(1, dtype=torch.bool)
        out = self._observation(obs, Events())
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=(), device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(keys.ACTION, None)
        if action is None:
            raise ValueError(
                f"the step input has no {keys.ACTION!r} entry; expected {keys.ACTION!r}: a float tensor of shape "
                f"{list(self.action_spec.shape)}, (vy, vz) in [-1, 1] (keys present: {list(tensordict.keys())})"
            )
        if not isinstance(action, torch.Tensor) or not torch.is_floating_point(action):
            got = action.dtype if isinstance(action, torch.Tensor) else type(action).__name__
            raise ValueError(f"action has dtype {got}; expected {self.action_spec}")
        if action.shape != (2,):
            raise ValueError(f"action has shape {tuple(action.shape)}; expected {self.action_spec}")
        action = action.detach().cpu().numpy()
        if not np.isfinite(action).all():
            raise ValueError(f"action {action.tolist()} holds NaN or inf; expected {self.action_spec}")
        obs, reward, terminated, truncated, events = self.sim.step(action)
        out = self._observation(obs, events)
        out.update(
            reward=torch.tensor([reward], dtype=torch.float32),
            done=torch.tensor([terminated or truncated]),
            terminated=torch.tensor([terminated]),
            truncated=torch.tensor([truncated]),
        )
        return TensorDict(out, batch_size=(), device=self.device)

    def set_layout_mix(self, train_share: float, shuffled_share: float) -> None:
        """The shares of the later resets that fly the train corridor and a shuffled one
        (:meth:`CorridorSim.set_layout_mix`); a ``ParallelEnv`` of these envs passes the call to each worker."""
        self.sim.set_layout_mix(train_share, shuffled_share)

    def layout_mix(self) -> tuple[float, float]:
        """``(train_share, shuffled_share)`` of the later resets."""
        return self.sim.config.train_share, self.sim.config.shuffled_share

    def rng_state(self) -> str:
        """The simulator generator's state (JSON text), for checkpoints; see :meth:`set_rng_state`."""
        return self.sim.rng_state()

    def set_rng_state(self, state: str) -> None:
        """Restore a state from :meth:`rng_state`."""
        self.sim.set_rng_state(state)

    def _set_seed(self, seed: int | None) -> None:
        self.sim.seed(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Disconnect the simulator; closing twice is harmless."""
        self.sim.close()
        super().close(raise_if_closed=False)
