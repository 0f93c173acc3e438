"""SharedTrunkTD3Loss: one MobileNetV2 for actor and critics, trained by the critic's loss only."""

import pytest
import torch
from torchrl.data import Bounded

from torchrl_vaenav import keys
from torchrl_vaenav.bench.update import synthetic_batch
from torchrl_vaenav.config import TrainConfig, validate
from torchrl_vaenav.models import make_agent, resolve_trunk
from torchrl_vaenav.objectives import SharedTrunkTD3Loss
from torchrl_vaenav.training.td3 import make_loss, make_optimizers

SPEC = Bounded(-1.0, 1.0, shape=(2,))
BATCH = 4


def build(trunk=None):
    torch.manual_seed(0)
    cfg = TrainConfig()
    cfg.model.name, cfg.model.trunk = "mobilenet", trunk
    actor, qvalue = make_agent("mobilenet", SPEC, trunk=trunk)
    loss, target = make_loss(cfg, actor, qvalue, SPEC, torch.device("cpu"))
    return actor, qvalue, loss, target, make_optimizers(cfg, loss, None)


def trunk_of(actor):
    return actor[0].module.front


def opt_params(optimizer):
    """The trainable tensors an optimizer steps (TD3Loss's parameter lists also hold the tanh's bounds, buffers)."""
    return {id(p) for group in optimizer.param_groups for p in group["params"] if p.requires_grad}


def test_mobilenet_shares_one_trunk_by_default_and_separate_keeps_two():
    actor, qvalue = make_agent("mobilenet", SPEC)
    assert trunk_of(actor) is qvalue.module.front
    actor, qvalue = make_agent("mobilenet", SPEC, trunk="separate")
    assert trunk_of(actor) is not qvalue.module.front
    actor, qvalue = make_agent("stm", SPEC)
    assert trunk_of(actor) is not qvalue.module.front


def test_the_trunk_is_in_the_critic_optimizer_only():
    actor, _, loss, _, optimizers = build()
    assert type(loss) is SharedTrunkTD3Loss
    trunk = {id(p) for p in trunk_of(actor).parameters()}
    assert trunk <= opt_params(optimizers["critic"])
    assert not trunk & opt_params(optimizers["actor"])
    # the actor's optimizer steps the policy's own fully connected layers
    assert {id(p) for p in actor[0].module.mlp.parameters()} == opt_params(optimizers["actor"])
    # one trunk: the critic's optimizer holds it once, beside the twin critic heads
    heads = {id(p) for p in loss.qvalue_network_params.values(True, True) if p.requires_grad}
    assert opt_params(optimizers["critic"]) == trunk | heads


def test_critic_trains_the_trunk_actor_reads_it_detached_and_the_target_moves_by_soft_update():
    actor, _, loss, target, optimizers = build()
    trunk = trunk_of(actor)
    batch = synthetic_batch("mobilenet", BATCH)
    weights = {n: p.detach().clone() for n, p in trunk.named_parameters()}
    first = ("net", "features", "0", "0", "weight")
    target_before = loss.target_encoder_network_params.get(first).clone()

    q_loss, _ = loss.value_loss(batch)
    optimizers["critic"].zero_grad()
    q_loss.backward()
    assert all(p.grad is not None for p in trunk.parameters()), "the critic's loss reaches the whole trunk"
    optimizers["critic"].step()
    moved = [n for n, p in trunk.named_parameters() if not torch.equal(p, weights[n])]
    assert moved, "a critic step trains the trunk the policy flies"
    assert batch[keys.FEATURES].shape == (BATCH, 32) and not batch[keys.FEATURES].requires_grad

    for p in trunk.parameters():
        p.grad = None
    a_loss, _ = loss.actor_loss(batch)
    optimizers["actor"].zero_grad()
    a_loss.backward()
    assert all(p.grad is None for p in trunk.parameters()), "the actor's loss leaves the trunk's gradients"
    assert all(p.grad is not None for p in actor[0].module.mlp.parameters())
    # without cached features (a fresh batch), the actor's loss encodes without gradient
    loss.actor_loss(synthetic_batch("mobilenet", BATCH))[0].backward()
    assert all(p.grad is None for p in trunk.parameters())

    assert torch.equal(loss.target_encoder_network_params.get(first), target_before), "only SoftUpdate moves it"
    target.step()
    tau = TrainConfig().optim.tau
    expected = torch.lerp(target_before, trunk.net.features[0][0].weight.detach(), tau)
    torch.testing.assert_close(loss.target_encoder_network_params.get(first), expected)
    assert not torch.equal(expected, target_before)


def test_checkpoint_round_trip_flies_the_same_actions_and_keeps_the_trunk_shared():
    actor, _, loss, _, optimizers = build()
    batch = synthetic_batch("mobilenet", BATCH)
    q_loss, _ = loss.value_loss(batch)
    q_loss.backward()
    optimizers["critic"].step()  # weights that differ from a fresh agent's
    saved = {"loss": loss.state_dict(), "actor": actor.state_dict()}

    torch.manual_seed(1)
    actor2, _, loss2, _, optimizers2 = build()
    loss2.load_state_dict(saved["loss"])
    actor2.load_state_dict(saved["actor"])
    pixels = synthetic_batch("mobilenet", 3).select(keys.PIXELS)
    actor.eval(), actor2.eval()
    with torch.no_grad():
        torch.testing.assert_close(actor2(pixels.clone())[keys.ACTION], actor(pixels.clone())[keys.ACTION])
    for name in ("target_encoder_network_params", "target_qvalue_network_params", "target_actor_network_params"):
        a, b = getattr(loss, name), getattr(loss2, name)
        assert all(torch.equal(a.get(k), b.get(k)) for k in a.keys(True, True)), name
    # after the load the policy's trunk is still the one the critic's optimizer steps
    assert {id(p) for p in trunk_of(actor2).parameters()} <= opt_params(optimizers2["critic"])


def test_separate_trunks_train_as_before_with_td3loss():
    actor, _, loss, _, optimizers = build("separate")
    assert type(loss).__name__ == "TD3Loss"
    assert not {id(p) for p in trunk_of(actor).parameters()} & opt_params(optimizers["critic"])


def test_bad_trunks_are_refused_with_what_is_accepted():
    actor, qvalue = make_agent("mobilenet", SPEC, trunk="separate")
    with pytest.raises(TypeError, match="sharing one front object"):
        SharedTrunkTD3Loss(actor, qvalue, action_spec=SPEC)
    with pytest.raises(ValueError, match=r"model.trunk must be one of \['shared', 'separate'\] or null"):
        resolve_trunk("mobilenet", "both")
    with pytest.raises(ValueError, match="model.trunk='shared' shares the MobileNetV2"):
        make_agent("stm", SPEC, trunk="shared")
    cfg = TrainConfig()
    cfg.model.trunk = "shared"  # stm
    with pytest.raises(ValueError, match="set model.trunk=null or 'separate'"):
        validate(cfg)
    assert resolve_trunk("mobilenet") == "shared" and resolve_trunk("single") == "separate"


def test_bench_compare_trunks_times_both_updates():
    from torchrl_vaenav.bench.update import compare_trunks

    out = compare_trunks(batch=2, threads=1, pairs=1)
    assert set(out["ms_per_td3_update"]) == {"shared", "separate"} and out["separate_over_shared"] > 0
