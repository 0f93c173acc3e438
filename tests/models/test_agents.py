import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.objectives import TD3Loss

from torchrl_vaenav.models import LSTMFront, make_agent, make_exploration, make_front, model_spec

SPEC = Bounded(-1.0, 1.0, shape=(2,))
STATES = {"single": (32,), "continuous": (4, 32), "stm": (4, 42)}


def observation(model, batch):
    if model == "mobilenet":
        return torch.randint(0, 256, (*batch, 3, 72, 178), dtype=torch.uint8)
    return torch.randn(*batch, *STATES[model])


def transitions(model, n):
    key = model_spec(model).state_key
    return TensorDict(
        {
            key: observation(model, (n,)),
            "action": torch.rand(n, 2) * 2 - 1,
            ("next", key): observation(model, (n,)),
            ("next", "reward"): torch.randn(n, 1),
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
        },
        batch_size=[n],
    )


@pytest.mark.parametrize("model", ["single", "continuous", "stm", "mobilenet"])
def test_builder_shapes(model):
    actor, qvalue = make_agent(model, SPEC)
    td = transitions(model, 3)
    out = actor(td.clone())
    assert out["action"].shape == (3, 2) and out["action"].abs().max() <= 1
    assert qvalue(out)["state_action_value"].shape == (3, 1)


@pytest.mark.parametrize("model", ["single", "continuous", "stm", "mobilenet"])
def test_one_td3_update_changes_what_it_should(model):
    torch.manual_seed(0)
    # TD3Loss trains separate fronts (mobilenet's default, one shared trunk: tests/objectives/test_shared_trunk.py)
    actor, qvalue = make_agent(model, SPEC, trunk="separate")
    td = transitions(model, 4 if model == "mobilenet" else 16)
    actor(td[:1].clone())
    loss = TD3Loss(
        actor, qvalue, action_spec=SPEC, num_qvalue_nets=2, deactivate_vmap=not model_spec(model).vmap_critics
    )
    loss.make_value_estimator(gamma=0.99)
    critic_opt = torch.optim.Adam(loss.qvalue_network_params.values(True, True), lr=1e-2)
    actor_opt = torch.optim.Adam(loss.actor_network_params.values(True, True), lr=1e-2)
    actor_before = {k: v.clone() for k, v in loss.actor_network_params.flatten_keys().items()}
    critic_before = {k: v.clone() for k, v in loss.qvalue_network_params.flatten_keys().items()}
    target_before = {k: v.clone() for k, v in loss.target_qvalue_network_params.flatten_keys().items()}

    q_loss, _ = loss.value_loss(td)
    critic_opt.zero_grad()
    q_loss.backward()
    critic_opt.step()
    actor_after = loss.actor_network_params.flatten_keys()
    assert all(torch.equal(actor_before[k], actor_after[k]) for k in actor_before), "a critic step leaves the actor"
    changed = [k for k, v in loss.qvalue_network_params.flatten_keys().items() if not torch.equal(v, critic_before[k])]
    assert changed and any("front" in k for k in changed) == (model != "single")

    critic_now = {k: v.clone() for k, v in loss.qvalue_network_params.flatten_keys().items()}
    a_loss, _ = loss.actor_loss(td)
    actor_opt.zero_grad()
    a_loss.backward()
    actor_opt.step()
    moved = [k for k, v in loss.actor_network_params.flatten_keys().items() if not torch.equal(v, actor_before[k])]
    assert moved, "an actor step changes the actor"
    critic_after = loss.qvalue_network_params.flatten_keys()
    # trainable weights only: MobileNetV2's BatchNorm running statistics move with every forward pass
    weights = [k for k, v in critic_after.items() if v.requires_grad]
    assert weights and all(torch.equal(critic_now[k], critic_after[k]) for k in weights), "actor step moved critic"
    target = loss.target_qvalue_network_params.flatten_keys()
    target_weights = [k for k in target_before if "running_" not in k and "num_batches" not in k]
    assert all(torch.equal(target_before[k], target[k]) for k in target_weights), "targets move only by SoftUpdate"
    # the module handed to the collector is the one being trained
    first_layer = actor[0].module.mlp[0].weight
    assert torch.equal(first_layer, loss.actor_network_params["module", "0", "module", "mlp", "0", "weight"])


def test_separate_fronts():
    actor, qvalue = make_agent("stm", SPEC)
    assert actor[0].module.front is not qvalue.module.front
    assert isinstance(actor[0].module.front, LSTMFront) and actor[0].module.front.features == 32


def test_lstm_front_rejects_wrong_stacks():
    with pytest.raises(ValueError, match="expected \\[..., 4, 42\\]"):
        make_front("stm")(torch.zeros(2, 3, 42))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (
            lambda: make_agent("resnet", SPEC),
            "unknown model 'resnet'; accepted: \\['single', 'continuous', 'stm', 'mobilenet'\\]",
        ),
        (lambda: make_exploration(make_agent("single", SPEC)[0], SPEC, kind="eps"), "unknown exploration 'eps'"),
        (lambda: make_exploration(make_agent("single", SPEC)[0], SPEC, scale=-1.0), "non-negative"),
    ],
)
def test_bad_names(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_mobilenet_front_channels_last_matches_the_contiguous_format():
    from torchrl_vaenav.models import MobileNetFront

    torch.manual_seed(0)
    fast, plain = MobileNetFront(), MobileNetFront(channels_last=False)
    plain.load_state_dict(fast.state_dict())
    conv = fast.net.features[0][0].weight
    assert conv.is_contiguous(memory_format=torch.channels_last) and not conv.is_contiguous()
    pixels = observation("mobilenet", (2, 3))
    torch.manual_seed(1)  # the same dropout mask (MobileNetV2's classifier) for both
    out_fast = fast(pixels)
    torch.manual_seed(1)
    out_plain = plain(pixels)
    assert out_fast.shape == (2, 3, 32)
    torch.testing.assert_close(out_fast, out_plain, rtol=1e-4, atol=1e-4)
    # gradients, in eval mode (in training mode they are sensitive to rounding: ReLU6 clamps, the batch
    # statistics of a small batch) and in float64: the deep layers' gradients of an untrained net are sums of
    # terms that cancel to 1e-18, where float32's different summation orders in the two formats differ by 0.1%
    plain.load_state_dict(fast.state_dict())  # the same batch-norm statistics: the forwards above updated both
    fast.eval().double(), plain.eval().double()
    assert fast.net.features[0][0].weight.is_contiguous(memory_format=torch.channels_last)
    unit = pixels.double() / 255  # float pixels in [0, 1], as the front takes them
    fast(unit).square().sum().backward()
    plain(unit).square().sum().backward()
    for (name, a), b in zip(fast.named_parameters(), plain.parameters(), strict=True):
        torch.testing.assert_close(a.grad, b.grad, rtol=1e-7, atol=1e-7 * b.grad.abs().max().item(), msg=name)
