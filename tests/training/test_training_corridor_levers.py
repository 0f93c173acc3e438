"""Training options for the whole corridor: n-step returns, a pretrained frozen VAE, spread training starts."""

import pytest
import torch
from smoke import smoke
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.postprocs import MultiStep

from torchrl_vaenav import keys
from torchrl_vaenav.checkpoint import CheckpointError, save_vae
from torchrl_vaenav.config import EnvConfig, layout_mix, validate
from torchrl_vaenav.models import ConvVAE, model_spec
from torchrl_vaenav.sim import CorridorSim
from torchrl_vaenav.training import Trainer, buffer_keys, collect_pose_frames, make_env
from torchrl_vaenav.training.buffer import STEPS, loss_keys, n_step_returns, refresh_states, stored


def trajectory(done_at: int, length: int = 8) -> TensorDict:
    done = torch.zeros(length, 1, dtype=torch.bool)
    done[done_at] = True
    return TensorDict(
        {
            "obs": torch.arange(length).float()[:, None],
            "next": {
                "obs": torch.arange(1, length + 1).float()[:, None],
                "reward": torch.ones(length, 1),
                "done": done.clone(),
                "terminated": done.clone(),
                "truncated": torch.zeros(length, 1, dtype=torch.bool),
            },
        },
        [length],
    )


def test_n_step_returns_end_windows_at_the_episode_end():
    out = n_step_returns(trajectory(done_at=4), gamma=0.5, n_steps=3)
    assert out["next", "obs"].flatten().tolist() == [3, 4, 5, 5, 5, 8, 8, 8]
    assert out[STEPS].flatten().tolist() == [3, 3, 3, 2, 1, 3, 2, 1]
    assert out["next", "reward"].flatten().tolist() == [1.75, 1.75, 1.75, 1.5, 1.0, 1.75, 1.5, 1.0]
    # steps 2..4 reach the terminal observation of step 4: no bootstrap from it
    assert out["next", "terminated"].flatten().tolist() == [False, False, True, True, True, False, False, False]
    assert out["next", "done"].flatten().tolist() == out["next", "terminated"].flatten().tolist()
    # what TorchRL's MultiStep alone gives: the flags of each window's first step
    raw = MultiStep(gamma=0.5, n_steps=3)(trajectory(done_at=4))
    assert raw["next", "terminated"].flatten().tolist()[2:4] == [False, False]


def test_n_step_returns_on_a_batch_of_workers():
    batch = torch.stack([trajectory(done_at=1), trajectory(done_at=6)])  # [workers, time]
    out = n_step_returns(batch, gamma=0.9, n_steps=2)
    assert out["next", "terminated"][0].flatten().tolist()[:2] == [True, True]
    assert out["next", "terminated"][1].flatten().tolist()[5:7] == [True, True]
    assert out[STEPS][1].flatten().tolist() == [2, 2, 2, 2, 2, 2, 1, 1]


def test_refresh_states_with_n_step_next_states(tmp_path):
    torch.manual_seed(0)
    cfg = smoke(tmp_path, "stm")
    spec = model_spec("stm")
    vae = ConvVAE()
    env = make_env(cfg, vae, seed=0)
    data = env.rollout(30, break_when_any_done=False)
    env.close()
    multi = n_step_returns(data, gamma=0.99, n_steps=3)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(64), batch_size=4)
    buffer.extend(multi.select(*buffer_keys(spec, n_steps=3), strict=False))
    with torch.no_grad():
        for p in vae.encoder.parameters():
            p.mul_(1.5)
    env = make_env(cfg, vae, seed=0)
    actions = iter(data[keys.ACTION])
    fresh = env.rollout(30, policy=lambda td: td.set(keys.ACTION, next(actions)), break_when_any_done=False)
    env.close()
    fresh_multi = n_step_returns(fresh, gamma=0.99, n_steps=3)
    refresh_states(buffer, vae.encoder, spec)
    kept = stored(buffer)
    assert torch.allclose(kept[keys.STATE][:30], fresh[keys.STATE], atol=1e-4)
    # every next state that is a later stored state is refreshed (the last windows of the rollout keep theirs)
    steps = kept[STEPS][:30].flatten()
    inside = ~kept["next", "done"][:30].flatten() & (torch.arange(30) + steps < 30)
    assert inside.sum() > 10
    assert torch.allclose(kept["next", keys.STATE][:30][inside], fresh_multi["next", keys.STATE][inside], atol=1e-4)
    assert STEPS in loss_keys(spec, n_steps=3) and STEPS not in loss_keys(spec)


def test_n_step_training_stores_steps(tmp_path):
    trainer = Trainer(smoke(tmp_path, "single", **{"optim.n_steps": 3}))
    try:
        result = trainer.run()
        steps = stored(trainer.buffer)[STEPS]
        assert result.counters.td3_updates > 0
        assert set(steps.unique().tolist()) <= {1, 2, 3} and (steps == 3).float().mean() > 0.5
    finally:
        trainer.close()


def test_a_frozen_pretrained_vae_never_changes(tmp_path):
    vae = ConvVAE()
    with torch.no_grad():
        for p in vae.parameters():
            p.add_(0.01)
    path = save_vae(tmp_path / "vae.pt", vae)
    trainer = Trainer(smoke(tmp_path, "stm", **{"vae.init": str(path), "vae.train": False}))
    try:
        result = trainer.run()
        assert result.counters.vae_updates == 0 and result.counters.td3_updates > 0
        for name, value in vae.state_dict().items():
            assert torch.equal(trainer.vae.state_dict()[name], value), name
    finally:
        trainer.close()


def test_only_training_envs_spread_their_starts(tmp_path):
    trainer = Trainer(smoke(tmp_path, "single", **{"env.start_spread": 0.5, "env.finish": "truncate"}))
    try:
        assert trainer.env.base_env.config.start_spread == 0.5
        trainer.evaluate(1)
        assert trainer.eval_env.base_env.config.start_spread == 0.0
        assert trainer.eval_env.base_env.config.finish == "truncate"
    finally:
        trainer.close()


@pytest.mark.parametrize(
    ("key", "weights", "layout"),
    [
        ("start_weights", [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], "train"),  # by slot
        ("start_obstacle_weights", [1.0] * 7 + [3.0, 3.0], "random"),  # by obstacle, wherever it stands
    ],
)
def test_only_training_envs_weight_their_starts(tmp_path, key, weights, layout):
    overrides = {"env.layout": layout, "env.start_spread": 0.5, f"env.{key}": weights}
    trainer = Trainer(smoke(tmp_path, "single", **overrides))
    try:
        assert getattr(trainer.env.base_env.config, key) == tuple(weights)
        trainer.evaluate(1)
        assert getattr(trainer.eval_env.base_env.config, key) is None
    finally:
        trainer.close()


def test_start_weights_match_the_layout(tmp_path):
    cfg = smoke(tmp_path, **{"env.start_spread": 0.5, "env.start_weights": [1.0] * 7})
    with pytest.raises(ValueError, match="env.start_weights: start_weights for layout 'train' got"):
        validate(cfg)


def test_vae_depth_range_reaches_the_vae_loss(tmp_path):
    for depth_range in (4.0, None):
        trainer = Trainer(smoke(tmp_path / str(depth_range), "single", **{"vae.depth_range": depth_range}))
        try:
            assert trainer.vae_loss.depth_range == depth_range
        finally:
            trainer.close()


def test_only_training_envs_mix_in_the_train_and_shuffled_corridors(tmp_path):
    overrides = {"env.layout": "random", "env.train_share": 0.5, "env.shuffled_share": 0.25}
    trainer = Trainer(smoke(tmp_path, "single", **overrides))
    try:
        assert trainer.env.base_env.config.train_share == 0.5
        assert trainer.env.base_env.config.shuffled_share == 0.25
        trainer.evaluate(1)
        assert trainer.eval_env.base_env.config.train_share == 0.0
        assert trainer.eval_env.base_env.config.shuffled_share == 0.0
        assert trainer.eval_env.base_env.config.layout == "random"
    finally:
        trainer.close()


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        ("vae.train", False, "vae.train=false freezes the VAE from the start: give the VAE to freeze with vae.init"),
        ("vae.init", "no/such/vae.pt", "vae.init: no file at 'no/such/vae.pt'"),
        ("env.start_spread", 2.0, "env.start_spread must be a share in \\[0, 1\\]"),
        ("env.train_share", 1.5, "env.train_share must be a share in \\[0, 1\\]"),
        ("env.train_share", 0.5, "env.layout must be one of \\['random', 'shuffled'\\], got 'train'"),
        ("env.shuffled_share", 0.5, "env.shuffled_share=0.5 mixes shuffled corridors into random ones"),
        ("env.start_weights", [1.0] * 8, "env.start_weights: .* weights spread starts, but start_spread is 0"),
        (
            "env.start_obstacle_weights",
            [1.0] * 9,
            "env.start_obstacle_weights: .* weights spread starts, but start_spread is 0",
        ),
        ("env.finish", "bonus", "env.finish: unknown 'bonus'; accepted: \\['terminal', 'truncate'\\]"),
        ("optim.n_steps", 0, "optim.n_steps must be a finite integer > 0"),
    ],
)
def test_bad_lever_configs(tmp_path, path, value, match):
    with pytest.raises(ValueError, match=match):
        validate(smoke(tmp_path, **{path: value}))


def test_pose_frames_cover_the_corridor():
    data = collect_pose_frames(120, seed=0, progress=False)
    assert data[keys.PIXELS].shape == (120, 3, 72, 178) and data[keys.DEPTH].dtype == torch.float32
    obstacles = data[keys.NEXT_OBSTACLE]
    assert len(set(obstacles.tolist())) >= 8, "frames before most obstacles"
    assert float(data[keys.DEPTH].max()) <= 1.0


def test_exploration_noise_decays_over_the_run_and_after_a_resume(tmp_path):
    changes = {"collector.exploration_final_scale": 0.05, "collector.total_frames": 200}
    trainer = Trainer(smoke(tmp_path, "single", **changes))
    noise = trainer.explore[-1]
    try:
        assert float(noise.sigma) == 1.0
        trainer.run()
        # 200 frames of 200: the noise's std went from 0.2 to 0.05
        assert float(noise.sigma) * float(noise.std) == pytest.approx(0.05, abs=1e-5)
    finally:
        trainer.close()
    half = Trainer(smoke(tmp_path, "single", **{**changes, "collector.total_frames": 400, "resume": True}))
    try:
        # resumed at 200 of 400 frames: half way from 0.2 to 0.05
        assert float(half.explore[-1].sigma) * 0.2 == pytest.approx(0.125, abs=1e-5)
    finally:
        half.close()


def test_periodic_evaluation_flies_each_of_eval_layouts(tmp_path):
    # a validation range (random-3001..3002: two fixed random corridors) beside drawn and fixed layouts
    overrides = {"env.layout": "random", "eval.layouts": ["train", "random", "random-3001..3002"], "eval.flights": 2}
    trainer = Trainer(smoke(tmp_path, "single", **overrides))
    try:
        trainer.run()
        last = trainer.history.eval[-1]
        assert sorted(last["layouts"]) == ["random", "random-3001", "random-3002", "train"] and last["flights"] == 8
        parts = list(last["layouts"].values())
        assert [part["flights"] for part in parts] == [2, 2, 2, 2]
        # best.pt is chosen on the mean over the corridors; counts are summed
        mean = sum(part["average_avoidance_rate"] for part in parts) / 4
        assert last["average_avoidance_rate"] == pytest.approx(mean)
        assert last["side_collisions"] == sum(part["side_collisions"] for part in parts)
        assert trainer._eval_envs["train"].base_env.config.layout == "train"
        # the final evaluation stays on the configured layout
        trainer.evaluate(1)
        assert trainer.eval_env.base_env.config.layout == "random"
        logged = trainer.out / "csv" / "scalars" / "eval"
        assert (logged / "train" / "average_avoidance_rate.csv").is_file()
        assert (logged / "random" / "average_distance_m.csv").is_file()
    finally:
        trainer.close()


@pytest.mark.parametrize(
    ("layouts", "match"),
    [
        (["train", "rearranged"], "'rearranged' is a test corridor"),
        (["train", "maze"], r"eval\.layouts: unknown test corridor 'maze'"),
        ([], "eval.layouts must be a non-empty list"),
        (["train", "train"], "eval.layouts names a corridor twice"),
    ],
)
def test_eval_layouts_refuses_test_and_unknown_corridors(tmp_path, layouts, match):
    with pytest.raises(ValueError, match=match):
        validate(smoke(tmp_path, **{"eval.layouts": layouts}))


def test_learning_rates_decay_over_the_run_and_after_a_resume(tmp_path):
    changes = {"optim.lr_final_scale": 0.1, "optim.actor_lr": 1e-3, "optim.critic_lr": 2e-3}
    trainer = Trainer(smoke(tmp_path, "single", **changes, **{"collector.total_frames": 200}))
    try:
        assert trainer.optimizers["actor"].param_groups[0]["lr"] == pytest.approx(1e-3)
        trainer.run()
        # 200 frames of 200: down to a tenth, the critics' as the actor's; the VAE's is left alone
        assert trainer.optimizers["actor"].param_groups[0]["lr"] == pytest.approx(1e-4)
        assert trainer.optimizers["critic"].param_groups[0]["lr"] == pytest.approx(2e-4)
        assert trainer.optimizers["vae"].param_groups[0]["lr"] == pytest.approx(trainer.cfg.vae.lr)
    finally:
        trainer.close()
    half = Trainer(smoke(tmp_path, "single", **changes, **{"collector.total_frames": 400, "resume": True}))
    try:
        # resumed at 200 of 400 frames: half way from 1e-3 to 1e-4, not the checkpoint's 1e-4
        assert half.optimizers["actor"].param_groups[0]["lr"] == pytest.approx(5.5e-4)
    finally:
        half.close()


def test_annealed_exploration_needs_the_policy_in_the_main_process(tmp_path):
    cfg = smoke(tmp_path, **{"collector.exploration_final_scale": 0.0, "collector.encode": "worker"})
    with pytest.raises(ValueError, match="needs collector.backend=local and collector.encode=main"):
        validate(cfg)


@pytest.mark.parametrize(
    ("curriculum", "changes", "match"),
    [
        ([[200, 1.0, 0.0], [100, 0.5, 0.5]], {}, "until_frames must increase from stage to stage; stage 1 has 100"),
        ([[100, 1.5, 0.0]], {}, "env.curriculum\\[0\\] \\(stage until 100 frames\\): env.train_share must be a share"),
        ([[100, 0.0, 0.5]], {"env.layout": "shuffled"}, "env.curriculum\\[0\\] .*mixes shuffled corridors"),
        ([[100, 0.7, 0.7]], {}, "env.curriculum\\[0\\] .*must be at most 1"),
        ([100, 1.0, 0.0], {}, "env.curriculum\\[0\\] must be \\[until_frames, train_share, shuffled_share\\]"),
        ([], {}, "env.curriculum must be null or a list of stages"),
        ([[100, 1.0, 0.0]], {"collector.encode": "worker"}, "needs collector.backend=local and collector.encode=main"),
    ],
)
def test_bad_curricula(tmp_path, curriculum, changes, match):
    cfg = smoke(tmp_path, **{"env.layout": "random", "env.curriculum": curriculum, **changes})
    with pytest.raises(ValueError, match=match):
        validate(cfg)


def test_layout_mix_follows_the_curriculum_stages():
    env = EnvConfig(
        layout="random", train_share=0.34, shuffled_share=0.33, curriculum=[[1000, 1, 0], [2000.0, 0.5, 0.5]]
    )
    assert [layout_mix(env, f) for f in (0, 999, 1000, 1999, 2000, 5000)] == [
        (1.0, 0.0), (1.0, 0.0), (0.5, 0.5), (0.5, 0.5), (0.34, 0.33), (0.34, 0.33)
    ]  # fmt: skip
    assert layout_mix(EnvConfig(layout="random", train_share=0.5), 0) == (0.5, 0.0)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_curriculum_moves_the_training_envs_on_and_leaves_the_eval_env(tmp_path, workers):
    overrides = {"env.layout": "random", "env.train_share": 0.2, "env.curriculum": [[200, 1.0, 0.0]]}
    trainer = Trainer(smoke(tmp_path, "single", **overrides, **{"collector.num_workers": workers}))
    try:
        assert trainer.env.base_env.layout_mix() == (1.0, 0.0)  # the first stage, from the first reset
        collection = trainer.make_collection(100)
        assert collection.collector.env.layout_mix() == ((1.0, 0.0) if workers == 1 else [(1.0, 0.0)] * workers)
        collection.set_layout_mix(0.5, 0.25)  # what the loop does when a stage ends, in every worker
        assert collection.collector.env.layout_mix() == ((0.5, 0.25) if workers == 1 else [(0.5, 0.25)] * workers)
        collection.shutdown()
        if workers == 1:
            trainer.run()  # passes 200 frames: the configured mix from there
            assert trainer.env.base_env.layout_mix() == (0.2, 0.0)
            assert trainer.eval_env.base_env.layout_mix() == (0.0, 0.0)
    finally:
        trainer.close()


def test_a_resumed_run_starts_in_the_stage_of_its_frames(tmp_path):
    overrides = {"env.layout": "random", "env.curriculum": [[100, 1.0, 0.0], [400, 0.0, 0.5]]}
    cfg = smoke(tmp_path, "single", **overrides, **{"collector.total_frames": 200})
    first = Trainer(cfg)
    try:
        first.run()
    finally:
        first.close()
    for workers in (1, 2):  # the main process's env, or the workers' envs the resumed run's collector builds
        changes = {"collector.total_frames": 300, "collector.num_workers": workers, "resume": True}
        trainer = Trainer(smoke(tmp_path, "single", **overrides, **changes))
        try:
            assert trainer.counters.frames == 200 and trainer.env.base_env.layout_mix() == (0.0, 0.5)
            collection = trainer.make_collection(100)
            assert collection.collector.env.layout_mix() == ((0.0, 0.5) if workers == 1 else [(0.0, 0.5)] * 2)
            collection.shutdown()
        finally:
            trainer.close()


def test_set_layout_mix_flies_the_train_corridor_from_the_next_reset():
    sim = CorridorSim(layout="random", width=32, height=16, seed=0)
    try:
        sim.reset()
        sim.set_layout_mix(1.0, 0.0)
        sim.reset()
        assert [o.id for o in sim.layout.obstacles] == list(range(1, 10))
        with pytest.raises(ValueError, match="train_share \\+ shuffled_share must be at most 1"):
            sim.set_layout_mix(0.7, 0.7)
    finally:
        sim.close()


def test_a_resume_may_extend_the_budget_but_not_change_what_is_learnt(tmp_path):
    cfg = smoke(tmp_path, "single", **{"collector.total_frames": 200, "replay_buffer.keep_last_dump": True})
    first = Trainer(cfg)
    try:
        first.run()
    finally:
        first.close()
    changed = smoke(tmp_path, "single", **{"collector.total_frames": 300, "resume": True, "env.start_spread": 0.5})
    with pytest.raises(CheckpointError, match="another configuration \\(env.start_spread: 0.0 -> 0.5\\)"):
        Trainer(changed)
    # the rule best.pt was chosen by stays: a new rule's scores are not comparable with the checkpoint's best
    changed = smoke(tmp_path, "single", **{"collector.total_frames": 300, "resume": True, "eval.select": "finish"})
    with pytest.raises(CheckpointError, match="another configuration \\(eval.select: 'eq2' -> 'finish'\\)"):
        Trainer(changed)
    extended = Trainer(smoke(tmp_path, "single", **{"collector.total_frames": 300, "resume": True}))
    try:  # a larger budget, with the buffer of the finished run's kept dump
        assert extended.counters.frames == 200 and extended.buffer_restored
        # the evaluation that chose best.pt, found again in the history
        assert extended.best_eval == first.best_eval and extended.best_eval["frames"] == first.best_eval["frames"]
        assert extended.run().counters.frames == 300
    finally:
        extended.close()
