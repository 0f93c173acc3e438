"""CompiledTD3Loss against TorchRL's TD3Loss: the same losses and gradients on the same parameters."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.objectives import TD3Loss

from torchrl_vaenav.bench.update import synthetic_batch
from torchrl_vaenav.models import make_agent
from torchrl_vaenav.objectives import CompiledTD3Loss

SPEC = Bounded(-1.0, 1.0, shape=(2,))


def _pair(model: str, *, spec=SPEC, compile: bool = False):
    """TD3Loss and CompiledTD3Loss over one actor and critic (the same initial parameters in both)."""
    torch.manual_seed(0)
    actor, qvalue = make_agent(model, spec)
    batch = synthetic_batch(model, 16, n_steps=3)
    batch["next", "terminated"][::3] = True  # some terminal targets, which must not bootstrap
    with torch.no_grad():
        actor(batch.clone())
    kwargs = dict(action_spec=spec, num_qvalue_nets=2, policy_noise=0.2, noise_clip=0.5, loss_function="l2")
    ref = TD3Loss(actor, qvalue, deactivate_vmap=model != "single", **kwargs)
    fast = CompiledTD3Loss(actor, qvalue, compile=compile, **kwargs)
    fast.load_state_dict(ref.state_dict())
    for loss in (ref, fast):
        loss.make_value_estimator(gamma=0.9)
    return ref, fast, batch


def _grads(loss_value, params):
    leaves = [leaf for leaf in params.values(True, True) if leaf.requires_grad]
    return torch.autograd.grad(loss_value, leaves, allow_unused=True)


def _same(ref_value, fast_value, ref_params, fast_params):
    assert torch.allclose(ref_value, fast_value, rtol=1e-5, atol=1e-6), (ref_value, fast_value)
    for a, b in zip(_grads(ref_value, ref_params), _grads(fast_value, fast_params), strict=True):
        if a is None or b is None:
            assert a is None and b is None
            continue
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-6), (a - b).abs().max()


def _losses_match(ref, fast, batch, *, seed: int) -> dict:
    """Both value losses under the same noise draw, and both actor losses: equal values and gradients. Returns
    the value losses' metadata, reference first."""
    torch.manual_seed(seed)  # both draw the smoothing noise first, with randn_like(action)
    ref_value, ref_meta = ref.value_loss(batch)
    torch.manual_seed(seed)
    fast_value, fast_meta = fast.value_loss(batch)
    _same(ref_value, fast_value, ref.qvalue_network_params, fast.qvalue_network_params)
    _same(ref.actor_loss(batch)[0], fast.actor_loss(batch)[0], ref.actor_network_params, fast.actor_network_params)
    return ref_meta, fast_meta


@pytest.mark.parametrize("model", ["single", "continuous", "stm"])
def test_value_and_actor_losses_equal_td3loss(model):
    ref, fast, batch = _pair(model)
    ref_meta, fast_meta = _losses_match(ref, fast, batch, seed=1)
    for key in ("target_value", "pred_value", "next_state_value", "td_error"):
        assert torch.allclose(ref_meta[key], fast_meta[key], rtol=1e-5, atol=1e-6), key


def test_a_terminal_transition_does_not_bootstrap():
    _, fast, batch = _pair("single")
    batch["next", "terminated"][:] = True
    _, meta = fast.value_loss(batch)
    assert torch.equal(meta["target_value"], batch["next", "reward"].squeeze(-1))


def test_bounds_other_than_unit_are_mapped_like_tanh_module():
    spec = Bounded(torch.tensor([-2.0, 0.0]), torch.tensor([2.0, 1.0]), shape=(2,))
    ref, fast, batch = _pair("single", spec=spec)
    batch["action"] = spec.rand((16,))
    _losses_match(ref, fast, batch, seed=2)


@pytest.mark.slow
def test_compiled_losses_equal_the_eager_ones():
    ref, fast, batch = _pair("stm", compile=True)
    _losses_match(ref, fast, batch, seed=3)


def test_refuses_what_it_does_not_compute():
    actor, qvalue = make_agent("single", SPEC)
    with torch.no_grad():
        actor(TensorDict({"state": torch.zeros(1, 32)}, [1]))
    with pytest.raises(ValueError, match="loss_function='l2'"):
        CompiledTD3Loss(actor, qvalue, action_spec=SPEC, loss_function="smooth_l1", compile=False)
    with pytest.raises(ValueError, match="num_qvalue_nets=2"):
        CompiledTD3Loss(actor, qvalue, action_spec=SPEC, num_qvalue_nets=3, compile=False)
    with pytest.raises(TypeError, match="make_agent builds"):
        CompiledTD3Loss(qvalue, qvalue, action_spec=SPEC, compile=False)
    mobile_actor, mobile_qvalue = make_agent("mobilenet", SPEC)
    with pytest.raises(TypeError, match="identity and LSTM fronts"):
        CompiledTD3Loss(mobile_actor, mobile_qvalue, action_spec=SPEC, compile=False)
    loss = CompiledTD3Loss(actor, qvalue, action_spec=SPEC, compile=False)
    loss.make_value_estimator(gamma=0.99)
    batch = synthetic_batch("single", 4)
    batch["priority_weight"] = torch.ones(4)
    with pytest.raises(ValueError, match="priority"):
        loss.value_loss(batch)


def test_make_loss_builds_it_for_optim_compile_with_td3loss_state_keys():
    from torchrl_vaenav.config import TrainConfig
    from torchrl_vaenav.training.td3 import make_loss

    cfg = TrainConfig()
    actor, qvalue = make_agent("stm", SPEC)
    with torch.no_grad():
        actor(synthetic_batch("stm", 2))
    ref, _ = make_loss(cfg, actor, qvalue, SPEC, torch.device("cpu"))
    cfg.optim.compile = True
    fast, _ = make_loss(cfg, actor, qvalue, SPEC, torch.device("cpu"))
    assert type(ref) is TD3Loss and type(fast) is CompiledTD3Loss
    # checkpoints written with one load into the other
    assert ref.state_dict().keys() == fast.state_dict().keys()
