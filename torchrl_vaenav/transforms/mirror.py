"""``MirrorLateral``: what the UAV would see and sense in the corridor mirrored about its centre plane.

The corridor's shell, the UAV's dynamics and the reward are symmetric under ``y -> -y``; the obstacles are not,
so the mirror image of a flight is a flight through another corridor (every obstacle on the other side) that the
simulator never renders. Its camera frame is the frame flipped left-right, its IMU reading the reading with the
lateral components negated (:data:`~torchrl_vaenav.sim.uav.IMU_MIRROR_SIGN`), its action the action with ``vy``
negated (:data:`ACTION_MIRROR_SIGN`). ``optim.mirror`` trains TD3 on a share of such mirrored transitions
(docs/training.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.data import Composite
from torchrl.envs.transforms import Transform

from torchrl_vaenav import keys
from torchrl_vaenav.sim.uav import IMU_MIRROR_SIGN

MIRROR_SUFFIX = "_mirror"
ACTION_MIRROR_SIGN = (-1.0, 1.0)  # (vy, vz): the lateral command changes sign, the vertical one does not


def mirrored(key: NestedKey) -> NestedKey:
    """The entry that holds the mirror image of ``key`` (``"state"`` -> ``"state_mirror"``, ``("next",
    "state")`` -> ``("next", "state_mirror")``)."""
    if isinstance(key, tuple):
        return (*key[:-1], key[-1] + MIRROR_SUFFIX)
    return key + MIRROR_SUFFIX


class MirrorLateral(Transform):
    """Writes ``pixels_mirror`` (``pixels [..., 3, H, W]`` flipped left-right) and ``imu_mirror`` (``imu [...,
    10]`` with ``v_y``, ``a_y`` and the quaternion's ``x`` negated) beside its inputs, which it keeps.

    Args:
        in_keys: which of ``pixels`` and ``imu`` to mirror (default both).

    Raises:
        ValueError: an entry other than ``pixels`` and ``imu``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_vaenav.envs import CorridorEnv
        >>> env = TransformedEnv(CorridorEnv(seed=0), MirrorLateral())
        >>> td = env.reset()
        >>> bool((td["pixels_mirror"] == td["pixels"].flip(-1)).all())
        True
    """

    def __init__(self, in_keys: Sequence = (keys.PIXELS, keys.IMU)) -> None:
        in_keys = list(in_keys)
        unknown = [k for k in in_keys if k not in (keys.PIXELS, keys.IMU)]
        if unknown or not in_keys:
            raise ValueError(
                f"MirrorLateral mirrors {keys.PIXELS!r} and {keys.IMU!r}, got in_keys={in_keys}: the mirror image of "
                "other entries is not defined here"
            )
        super().__init__(in_keys=in_keys, out_keys=[mirrored(k) for k in in_keys])
        self.register_buffer("imu_sign", torch.as_tensor(IMU_MIRROR_SIGN))

    def _mirror(self, key: str, value: torch.Tensor) -> torch.Tensor:
        if key == keys.PIXELS:
            return value.flip(-1)
        return value * self.imu_sign.to(value.dtype)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            next_tensordict.set(out_key, self._mirror(in_key, next_tensordict.get(in_key)))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            observation_spec[out_key] = observation_spec[in_key].clone()
        return observation_spec


def mirror_share(
    sample: TensorDictBase, state_key: str, share: float, *, generator: torch.Generator | None = None
) -> TensorDictBase:
    """Replace a random ``share`` of a TD3 batch by its mirror images, and drop the mirrored entries.

    Each transition is drawn independently (``rand < share``): its ``state`` and ``("next", "state")`` become the
    stored ``state_mirror`` and ``("next", "state_mirror")``, its action's ``vy`` changes sign. Reward and done
    flags stay: the reward and the collisions are the same in the mirrored corridor.

    Raises:
        ValueError: ``share`` outside [0, 1].
        KeyError: the sample lacks the mirrored states (a buffer filled without ``optim.mirror``).
    """
    if not 0 <= share <= 1:
        raise ValueError(f"the mirrored share must lie in [0, 1], got {share!r}")
    entries = [state_key, ("next", state_key)]
    missing = [mirrored(k) for k in entries if mirrored(k) not in sample.keys(True)]
    if missing:
        raise KeyError(f"the sample has no {missing}: the buffer was filled without the mirrored states")
    flip = torch.rand(sample.batch_size[:1], generator=generator) < share
    for key in entries:
        value = sample.get(key)
        mask = flip.reshape(-1, *([1] * (value.dim() - 1))).to(value.device)
        sample.set(key, torch.where(mask, sample.get(mirrored(key)), value))
    action = sample.get(keys.ACTION)
    sign = torch.tensor(ACTION_MIRROR_SIGN, dtype=action.dtype, device=action.device)
    mask = flip.reshape(-1, *([1] * (action.dim() - 1))).to(action.device)
    sample.set(keys.ACTION, torch.where(mask, action * sign, action))
    return sample.exclude(*(mirrored(k) for k in entries))
