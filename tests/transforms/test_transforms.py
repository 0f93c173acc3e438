import pytest
import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, EnvCreator, ParallelEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_vaenav import keys
from torchrl_vaenav.envs import CorridorEnv
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.transforms import VAEEncode, make_transforms

STATE_SHAPES = {"single": (32,), "continuous": (4, 32), "stm": (4, 42)}


@pytest.fixture(scope="module")
def vae():
    torch.manual_seed(0)
    return ConvVAE()


def make_env(seed=0):
    return CorridorEnv(seed=seed)


def test_encode_on_reset_and_step(vae):
    env = TransformedEnv(make_env(), VAEEncode(vae))
    check_env_specs(env)
    td = env.rollout(3)
    assert td[keys.LATENT].shape == (3, 32) and td["next", keys.LATENT].shape == (3, 32)
    assert torch.allclose(td[keys.LATENT][0], vae.encode(td[keys.PIXELS][0]), atol=1e-6)
    assert keys.PIXELS in td.keys(), "pixels stay for the VAE's own training"
    env.close()


def test_no_graph_through_the_env(vae):
    env = TransformedEnv(make_env(), VAEEncode(vae))
    td = env.rollout(2)
    assert all(p.requires_grad for p in vae.parameters())
    for key in (keys.LATENT, ("next", keys.LATENT)):
        assert not td[key].requires_grad and td[key].grad_fn is None
    env.close()


def test_transform_sees_weight_updates_made_after_it_was_built():
    torch.manual_seed(1)
    vae = ConvVAE()
    env = TransformedEnv(make_env(), VAEEncode(vae))
    before = env.reset(seed=5)[keys.LATENT].clone()
    optim = torch.optim.SGD(vae.parameters(), lr=0.1)
    vae.encoder.mean.weight.grad = torch.ones_like(vae.encoder.mean.weight)
    optim.step()
    td = env.reset(seed=5)
    assert not torch.allclose(before, td[keys.LATENT])
    assert torch.allclose(td[keys.LATENT], vae.encode(td[keys.PIXELS]), atol=1e-6)
    assert env.transform.encoder is vae.encoder
    assert not any(k.startswith("_encoder") for k in env.state_dict()), "held by reference, not copied"
    env.close()


@pytest.mark.parametrize("model", ["single", "continuous", "stm"])
def test_stacks_on_the_env(vae, model):
    env = TransformedEnv(make_env(), make_transforms(model, vae))
    check_env_specs(env)
    td = env.rollout(6)
    assert td[keys.STATE].shape == (6, *STATE_SHAPES[model])
    if model != "single":
        first = td[keys.STATE][0]
        assert (first == first[-1]).all(), "a new episode repeats its first frame"
        nxt = td["next", keys.STATE]
        assert torch.equal(nxt[1][:-1], nxt[0][1:]), "consecutive stacks are shifted by one frame"
        assert torch.equal(nxt[0][-1, :32], td["next", keys.LATENT][0])
    if model == "stm":
        assert torch.equal(td["next", keys.STATE][2][-1, 32:], td["next", keys.IMU][2]), "latent first, then IMU"
    env.close()


@pytest.mark.parametrize("model", ["single", "continuous", "stm"])
def test_stacks_on_a_parallel_env(vae, model):
    penv = ParallelEnv(2, EnvCreator(make_env))
    env = TransformedEnv(penv, make_transforms(model, vae))
    try:
        check_env_specs(env)
        td = env.rollout(3)
        assert td[keys.STATE].shape == (2, 3, *STATE_SHAPES[model])
    finally:
        env.close()


def test_on_replay_buffer_samples(vae):
    env = TransformedEnv(make_env(), make_transforms("stm", vae))
    data = env.rollout(8)
    env.close()
    encode = VAEEncode(vae, in_keys=[keys.PIXELS, ("next", keys.PIXELS)], out_keys=["fresh", ("next", "fresh")])
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(16), batch_size=4, transform=encode)
    buffer.extend(data.exclude(keys.LATENT, ("next", keys.LATENT)))
    sample = buffer.sample()
    assert sample["fresh"].shape == (4, 32) and sample["next", "fresh"].shape == (4, 32)
    assert torch.allclose(sample["fresh"], vae.encode(sample[keys.PIXELS]), atol=1e-6)
    assert torch.allclose(sample["fresh"], sample[keys.STATE][:, -1, :32], atol=1e-5)


def test_mobilenet_needs_no_vae():
    stack = make_transforms("mobilenet", None)
    assert isinstance(stack, Compose) and len(stack) == 0


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        (("sngle", None), {}, "unknown model 'sngle'; accepted: \\['single', 'continuous', 'stm', 'mobilenet'\\]"),
        (("stm", None), {}, "needs a ConvVAE"),
        (("stm", ConvVAE()), {"frames": 0}, "frames must be a positive integer"),
    ],
)
def test_bad_stacks(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_transforms(*args, **kwargs)


def test_bad_encoder_and_image_size(vae):
    with pytest.raises(ValueError, match="needs a ConvVAE or its Encoder"):
        VAEEncode(torch.nn.Linear(2, 2))
    with pytest.raises(ValueError, match="encoder expects \\[..., 3, 72, 178\\]"):
        TransformedEnv(CorridorEnv(width=32, height=16), VAEEncode(vae)).observation_spec  # noqa: B018
