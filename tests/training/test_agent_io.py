import pytest
import torch
from smoke import smoke

from torchrl_vaenav import keys
from torchrl_vaenav.agent_io import CHECKPOINT_KIND, save_agent
from torchrl_vaenav.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_vaenav.evaluation import fly_policy
from torchrl_vaenav.training import Trainer, load_agent


def test_load_agent_reproduces_the_trained_actor(tmp_path):
    cfg = smoke(tmp_path, "continuous")
    cfg.collector.total_frames = 200
    trainer = Trainer(cfg)
    trainer.run()
    agent = load_agent(tmp_path / "continuous" / "latest.pt")
    env = agent.make_env(seed=3)
    td = env.reset()
    with torch.no_grad():
        ours = agent.actor(td.clone())[keys.ACTION]
        theirs = trainer.actor(td.clone())[keys.ACTION]
    assert torch.allclose(ours, theirs)
    records = fly_policy(env, agent.actor, [0, 1], progress=False)
    assert len(records) == 2 and all(r.steps >= 1 for r in records)
    # the flying part alone: same actions, a fraction of the size
    small = save_agent(tmp_path / "continuous" / "latest.pt", tmp_path / "agent.pt")
    assert small.stat().st_size < 0.5 * (tmp_path / "continuous" / "latest.pt").stat().st_size
    with torch.no_grad():
        assert torch.allclose(load_agent(small).actor(td.clone())[keys.ACTION], ours)
    trainer.close()
    env.close()


def test_a_cuda_checkpoint_loads_on_the_cpu(tmp_path):
    cfg = smoke(tmp_path, "single")
    cfg.collector.total_frames = 200
    trainer = Trainer(cfg)
    trainer.run()
    trainer.close()
    data = load_checkpoint(tmp_path / "single" / "latest.pt", kind=CHECKPOINT_KIND)
    data["config"]["device"] = "cuda"  # as a run on a GPU records it
    data.pop("sha256")
    path = save_checkpoint(
        tmp_path / "cuda.pt",
        {k: v for k, v in data.items() if k not in ("format", "version", "kind")},
        kind=CHECKPOINT_KIND,
    )
    agent = load_agent(path)
    assert agent.config.device == "cpu" and next(agent.actor.parameters()).device.type == "cpu"
    env = agent.make_env(seed=0)
    assert fly_policy(env, agent.actor, [0], progress=False)[0].steps >= 1
    env.close()


def test_load_agent_rejects_other_checkpoints(tmp_path):
    path = save_checkpoint(tmp_path / "x.pt", {"config": {"model": {"name": "stm"}}}, kind="vae")
    with pytest.raises(CheckpointError, match="holds a 'vae', expected a 'td3-agent'"):
        load_agent(path)
    bad = save_checkpoint(
        tmp_path / "y.pt", {"config": {"model": {"name": "stm"}}, "counters": {}}, kind=CHECKPOINT_KIND
    )
    with pytest.raises(CheckpointError, match="does not match a 'stm' agent"):
        load_agent(bad)


def test_same_policy_compares_the_actor_and_vae_weights(tmp_path):
    from torchrl_vaenav.agent_io import same_policy

    cfg = smoke(tmp_path, "single")
    cfg.collector.total_frames = 200
    trainer = Trainer(cfg)
    trainer.run()
    trainer.close()
    latest = tmp_path / "single" / "latest.pt"
    data = load_checkpoint(latest, kind=CHECKPOINT_KIND)
    data.pop("sha256")
    plain = {k: v for k, v in data.items() if k not in ("format", "version", "kind")}
    # the same weights with other counters (as best.pt saved at the last evaluation): the same pilot
    copy = save_checkpoint(
        tmp_path / "copy.pt", {**plain, "counters": {**plain["counters"], "flights": 0}}, kind=CHECKPOINT_KIND
    )
    assert same_policy(latest, copy)
    for part in ("actor", "vae"):
        moved = dict(plain[part])
        name = next(k for k, v in moved.items() if v.is_floating_point())
        moved[name] = moved[name] + 1e-6
        other = save_checkpoint(tmp_path / f"{part}.pt", {**plain, part: moved}, kind=CHECKPOINT_KIND)
        assert not same_policy(latest, other), part
    with pytest.raises(CheckpointError):
        same_policy(latest, tmp_path / "missing.pt")
