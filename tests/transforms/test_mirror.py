"""The mirror-image augmentation (optim.mirror): the mirrored frame, IMU and action, their states, the batch swap."""

import numpy as np
import pytest
import torch
from smoke import smoke
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from torchrl_vaenav import keys
from torchrl_vaenav.config import validate
from torchrl_vaenav.envs import CorridorEnv
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.sim import CorridorSim
from torchrl_vaenav.sim.uav import IMU_MIRROR_SIGN, imu_reading
from torchrl_vaenav.training import Trainer
from torchrl_vaenav.training.buffer import stored
from torchrl_vaenav.transforms import make_transforms
from torchrl_vaenav.transforms.mirror import MirrorLateral, mirror_share, mirrored


def test_a_frame_flipped_left_right_is_the_view_from_the_mirrored_position():
    """Before the centred pillar O1 (symmetric, like the shell), the depth seen from y = -d is the depth seen from
    y = +d flipped left-right, and unlike the unflipped one."""
    sim = CorridorSim(seed=0)
    try:
        sim.reset()
        z = float(sim.position[2])
        for d in (0.4, 0.9):
            _, left = sim.render_camera((1.5, d, z))
            _, right = sim.render_camera((1.5, -d, z))
            left, right = np.minimum(left, 4.0), np.minimum(right, 4.0)  # O2, behind O1, is not symmetric
            flipped = np.abs(left - right[:, ::-1]).mean()
            assert flipped < 0.1 and np.abs(left - right).mean() > 10 * flipped
    finally:
        sim.close()


def test_the_mirrored_imu_is_the_reading_of_the_mirrored_motion():
    rng = np.random.default_rng(0)
    flip = np.array([1.0, -1.0, 1.0])
    for _ in range(20):
        v, a = rng.normal(size=3), rng.normal(size=3) * 3
        np.testing.assert_allclose(imu_reading(v * flip, a * flip), imu_reading(v, a) * IMU_MIRROR_SIGN, atol=1e-6)


def test_mirror_lateral_writes_the_mirror_images_beside_its_inputs():
    env = TransformedEnv(CorridorEnv(seed=0), MirrorLateral())
    td = env.rollout(3)
    assert torch.equal(td["next", "pixels_mirror"], td["next", keys.PIXELS].flip(-1))
    sign = torch.as_tensor(IMU_MIRROR_SIGN)
    assert torch.equal(td["next", "imu_mirror"], td["next", keys.IMU] * sign)
    assert torch.equal(td["imu_mirror"][0], td[keys.IMU][0] * sign)  # the reset too
    with pytest.raises(ValueError, match="mirrors 'pixels' and 'imu'"):
        MirrorLateral(in_keys=["depth"])


@pytest.mark.parametrize("model", ["single", "stm"])
def test_mirrored_states_are_the_states_of_the_mirrored_frames(model):
    torch.manual_seed(0)
    vae = ConvVAE()
    env = TransformedEnv(CorridorEnv(seed=0), make_transforms(model, vae, mirror=True))
    td = env.rollout(5, break_when_any_done=False)["next"]
    assert "pixels_mirror" not in td.keys(), "the flipped frames are encoded, not kept"
    state = td["state_mirror"][-1]
    frame = state[-1] if model == "stm" else state
    mean, _ = vae.encoder(td[keys.PIXELS][-1].flip(-1)[None])
    torch.testing.assert_close(frame[:32], mean[0], atol=1e-5, rtol=0)
    if model == "stm":
        torch.testing.assert_close(frame[32:], td[keys.IMU][-1] * torch.as_tensor(IMU_MIRROR_SIGN))
        torch.testing.assert_close(state[:-1], td["state_mirror"][-2][1:])  # stacked like the state
    plain = TransformedEnv(CorridorEnv(seed=0), make_transforms(model, vae)).reset()
    assert "state_mirror" not in plain.keys()


def batch(n=64):
    return TensorDict(
        {
            "state": torch.zeros(n, 4, 3),
            "state_mirror": torch.ones(n, 4, 3),
            keys.ACTION: torch.tensor([[0.5, 0.25]]).expand(n, 2).clone(),
            "next": {"state": torch.zeros(n, 4, 3) + 2, "state_mirror": torch.ones(n, 4, 3) + 2},
        },
        [n],
    )


def test_mirror_share_swaps_whole_transitions():
    out = mirror_share(batch(), "state", 0.5, generator=torch.Generator().manual_seed(0))
    assert mirrored("state") not in out.keys() and ("next", "state_mirror") not in out.keys(True)
    swapped = out["state"][:, 0, 0] == 1
    assert 0 < int(swapped.sum()) < 64
    assert torch.equal(out["next", "state"][:, 0, 0] == 3, swapped), "state and next state swap together"
    assert torch.equal(out[keys.ACTION][:, 0], torch.where(swapped, -0.5, 0.5))
    assert torch.equal(out[keys.ACTION][:, 1], torch.full((64,), 0.25)), "vz keeps its sign"
    assert bool((mirror_share(batch(), "state", 0.0)["state"] == 0).all())
    assert bool((mirror_share(batch(), "state", 1.0)["state"] == 1).all())
    with pytest.raises(KeyError, match="without the mirrored states"):
        mirror_share(batch().exclude("state_mirror"), "state", 0.5)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        mirror_share(batch(), "state", 1.5)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"optim.mirror": 1.2}, r"optim.mirror must be a share in \[0, 1\]"),
        ({"optim.mirror": -0.1}, "optim.mirror must be a finite number >= 0"),
        ({"optim.mirror": 0.5, "model.name": "mobilenet"}, "set optim.mirror=0"),
        ({"optim.mirror": 0.5, "vae.refresh_every": 1000}, "vae.refresh_every"),
    ],
)
def test_bad_mirror_settings_are_refused(tmp_path, changes, match):
    with pytest.raises(ValueError, match=match):
        validate(smoke(tmp_path, "stm", **changes))


def test_training_with_mirror_keeps_the_mirrored_states_and_evaluates_without(tmp_path):
    trainer = Trainer(smoke(tmp_path, "stm", **{"optim.mirror": 0.5, "optim.n_steps": 3}))
    try:
        result = trainer.run()
        assert result.counters.td3_updates > 0
        kept = stored(trainer.buffer)
        assert kept["state_mirror"].shape == kept["state"].shape and ("next", "state_mirror") in kept.keys(True)
        assert not torch.equal(kept["state_mirror"], kept["state"])
        assert "state_mirror" not in trainer.eval_env.reset().keys()
    finally:
        trainer.close()
