import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from durable import durable, record_fsyncs
from smoke import smoke
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_vaenav import keys
from torchrl_vaenav.agent_io import CHECKPOINT_KIND
from torchrl_vaenav.checkpoint import CheckpointError, load_checkpoint
from torchrl_vaenav.config import validate
from torchrl_vaenav.models import ConvVAE, model_spec
from torchrl_vaenav.run_logs import read_scalars
from torchrl_vaenav.training import Trainer, buffer_keys, make_env, train
from torchrl_vaenav.training.buffer import refresh_states, stored
from torchrl_vaenav.training.lanes import MAX_SKIPPED_IN_A_ROW

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        ("model.name", "resnet", "model.name: unknown model 'resnet'; accepted"),
        ("optim.actor_lr", 0.0, "optim.actor_lr must be a finite number > 0"),
        ("optim.critic_lr", -1e-3, "optim.critic_lr must be"),
        ("model.frames", 0, "model.frames must be a finite integer > 0"),
        ("replay_buffer.batch_size", 10**6, "replay_buffer.batch_size \\(1000000\\) is larger than"),
        ("collector.exploration", "eps", "collector.exploration: unknown 'eps'; accepted: \\['gaussian', 'ou'\\]"),
        ("optim.gamma", 1.0, "optim.gamma must lie in \\(0, 1\\)"),
        ("env.layout", "maze", "unknown layout 'maze'"),
        ("device", "tpu", "device: unknown 'tpu'; accepted: 'auto', 'cpu', 'cuda', 'cuda:N'"),
    ],
)
def test_bad_configs(tmp_path, path, value, match):
    with pytest.raises(ValueError, match=match):
        validate(smoke(tmp_path, **{path: value}))


@pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is present")
def test_cuda_requested_without_a_gpu(tmp_path):
    with pytest.raises(ValueError, match="torch sees no CUDA device here; use device=cpu or device=auto"):
        validate(smoke(tmp_path, device="cuda"))
    assert Trainer(smoke(tmp_path, device="auto")).device == torch.device("cpu")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_training_on_cuda(tmp_path):
    cfg = smoke(tmp_path, "stm", device="cuda")
    trainer = Trainer(cfg)
    result = trainer.run()
    trainer.close()
    assert result.counters.frames == 300 and result.counters.td3_updates > 0
    assert next(trainer.actor.parameters()).is_cuda and next(trainer.vae.parameters()).is_cuda
    assert stored(trainer.buffer)[keys.PIXELS].device.type == "cpu"


def test_training_updates_the_env_encoder_and_logs(tmp_path):
    cfg = smoke(tmp_path, "stm")
    trainer = Trainer(cfg)
    encoder = trainer.env.transform[0].encoder
    assert encoder is trainer.vae.encoder
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    result = trainer.run()
    trainer.close()
    assert result.counters.frames == 300 and result.counters.vae_updates > 2 and result.counters.td3_updates > 0
    assert any(not torch.equal(before[k], v) for k, v in encoder.state_dict().items()), "VAE updates reach the env"
    scalars = read_scalars(cfg.output_dir)
    assert {"train/loss_qvalue", "train/vae_loss_reconstruction", "eval/average_avoidance_rate"} <= set(scalars)
    assert (Path(cfg.output_dir) / "latest.pt").exists() and (Path(cfg.output_dir) / "best.pt").exists()
    # every training flight's obstacles passed, counted per slot in summary.json and drawn
    passed = trainer.history.flight_passed
    assert len(passed) == result.counters.flights > 0
    counts = json.loads((Path(cfg.output_dir) / "summary.json").read_text())["training_flights_by_obstacle"]
    assert counts["reached"][0] == len(passed) and counts["passed"][0] == sum(p >= 1 for p in passed)
    assert "train/flight_obstacles_passed" in scalars
    assert (Path(cfg.output_dir) / "training_obstacles.png").is_file()


def test_resume_continues_counters_and_curves(tmp_path):
    first = smoke(tmp_path, "single")
    first.collector.total_frames = 200
    before = train(first)
    steps_before = [s for s, _ in read_scalars(first.output_dir)["train/flights"]]
    resumed = dataclasses.replace(first, resume=True)
    resumed.collector = dataclasses.replace(first.collector, total_frames=400)
    result = train(resumed)
    assert result.counters.frames == 400
    # the time per part carries on over a resume, so the rates (updates / seconds) count both processes'
    assert before.timing.td3 > 0 and result.timing.td3 > before.timing.td3
    again = Trainer(dataclasses.replace(resumed, resume=True))
    try:
        # the loop's parts (the final save and the final evaluation come after the checkpoint)
        for part in ("collect", "td3", "vae", "refresh"):
            assert getattr(again.timing, part) == getattr(result.timing, part), part
    finally:
        again.close()
    steps = [s for s, _ in read_scalars(first.output_dir)["train/flights"]]
    assert steps[: len(steps_before)] == steps_before
    assert steps == sorted(set(steps)), "no gap-filling duplicates: every logged step once, in order"
    assert steps[-1] == 400


def test_resume_rejects_another_model(tmp_path):
    cfg = smoke(tmp_path, "single")
    cfg.collector.total_frames = 200
    train(cfg)
    other = dataclasses.replace(cfg, resume=True, model=dataclasses.replace(cfg.model, name="continuous"))
    with pytest.raises(CheckpointError, match="holds a 'single' agent, not 'continuous'"):
        Trainer(other)


@pytest.mark.parametrize("model", ["single", "continuous", "stm"])
def test_refresh_states_matches_a_fresh_encoding(tmp_path, model):
    torch.manual_seed(0)
    cfg = smoke(tmp_path, model)
    vae = ConvVAE()
    env = make_env(cfg, vae, seed=0)
    data = env.rollout(30, break_when_any_done=False)
    env.close()
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(64), batch_size=4)
    buffer.extend(data.select(*buffer_keys(model_spec(model)), strict=False))  # one env: no "worker" entry
    with torch.no_grad():
        for p in vae.encoder.parameters():
            p.mul_(1.5)  # the encoder moved on: stored states are stale
    env = make_env(cfg, vae, seed=0)
    actions = iter(data[keys.ACTION])
    fresh = env.rollout(30, policy=lambda td: td.set(keys.ACTION, next(actions)), break_when_any_done=False)
    env.close()
    assert torch.equal(fresh[keys.PIXELS], data[keys.PIXELS]), "the same flight, replayed"
    assert not torch.allclose(stored(buffer)[keys.STATE][:30], fresh[keys.STATE], atol=1e-4)
    refresh_states(buffer, vae.encoder, model_spec(model))
    kept = stored(buffer)
    assert torch.allclose(kept[keys.STATE][:30], fresh[keys.STATE], atol=1e-4)
    follows = ~fresh["next", "done"].reshape(-1)[:-1]
    assert torch.allclose(kept["next", keys.STATE][:29][follows], fresh["next", keys.STATE][:29][follows], atol=1e-4)


def run_recipe(*args, timeout=600):
    return subprocess.run(
        [sys.executable, "recipes/train.py", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def test_mobilenet_flies_on_its_batchnorm_running_statistics_and_trains_on_batch_statistics(tmp_path):
    """BatchNorm in eval mode while the policy collects and is evaluated, in train mode in the TD3 updates."""
    cfg = smoke(tmp_path, "mobilenet", **{"replay_buffer.batch_size": 4, "optim.utd_ratio": 0.02})
    trainer = Trainer(cfg)
    seen, updating = [], [False]
    norms = [m for m in trainer.actor.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert norms, "mobilenet's MobileNetV2 has BatchNorm layers"
    hook = norms[0].register_forward_pre_hook(lambda module, args: seen.append((updating[0], module.training)))
    run_lanes = trainer.lanes.run

    def lanes_run(*args, **kwargs):
        updating[0] = True
        try:
            return run_lanes(*args, **kwargs)
        finally:
            updating[0] = False

    trainer.lanes.run = lanes_run
    try:
        result = trainer.run()
    finally:
        hook.remove()
        trainer.close()
    assert result.counters.td3_updates > 0
    flying = [training for during_update, training in seen if not during_update]
    training = [training for during_update, training in seen if during_update]
    assert flying and not any(flying), "the policy flew with BatchNorm on a frame's own statistics"
    assert training and all(training), "a TD3 update ran BatchNorm on its running statistics"


@pytest.mark.parametrize("model", ["single", "continuous", "stm", "mobilenet"])
def test_train_recipe(tmp_path, model):
    extra = ["optim.utd_ratio=0.02", "replay_buffer.batch_size=4"] if model == "mobilenet" else []
    out = run_recipe(f"model={model}", "preset=smoke", f"output_dir={tmp_path}/{model}", *extra)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"{model}: 400 env frames" in out.stdout
    for corridor in ("train", "rearranged"):  # the paper recipe's plan: latest.pt on both corridors
        assert f"test flights of latest.pt on {corridor}: finish share " in out.stdout


def test_train_recipe_rejects_bad_values(tmp_path):
    out = run_recipe("model=resnet", f"output_dir={tmp_path}", timeout=120)
    assert out.returncode != 0 and "resnet" in out.stderr
    out = run_recipe("preset=smoke", "optim.actor_lr=0", f"output_dir={tmp_path}", timeout=120)
    assert out.returncode == 2 and "optim.actor_lr must be a finite number > 0" in out.stderr


def test_ctrl_c_saves_a_checkpoint_and_exits_cleanly(tmp_path):
    import signal
    import time

    from torchrl_vaenav.agent_io import CHECKPOINT_KIND
    from torchrl_vaenav.checkpoint import load_checkpoint

    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "recipes/train.py",
            "model=single",
            "preset=smoke",
            "collector.total_frames=100000",
            "checkpoint_every=100000",
            f"output_dir={out}",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 120
    while not (out / "csv" / "scalars" / "train" / "flights.csv").exists():
        assert time.time() < deadline and proc.poll() is None, "training never started"
        time.sleep(0.5)
    time.sleep(2)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr[-2000:]
    assert "interrupted: checkpoint saved" in stdout
    assert not (out / "result.json").exists(), "an interrupted run must not look finished to scripts/study.sh"
    data = load_checkpoint(out / "latest.pt", kind=CHECKPOINT_KIND)
    assert 0 < data["counters"]["frames"] < 100000


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_signal_during_an_update_lets_that_update_finish_then_saves(tmp_path, monkeypatch, signame):
    import os
    import signal

    from torchrl_vaenav.agent_io import CHECKPOINT_KIND
    from torchrl_vaenav.checkpoint import load_checkpoint

    cfg = smoke(tmp_path, "single", **{"eval.final_flights": 0})
    cfg.collector.total_frames = 100000
    trainer = Trainer(cfg)
    update, started, finished = trainer.lanes.td3.update, [], []

    def interrupted_update():
        started.append(1)
        if len(started) == 3:
            os.kill(os.getpid(), getattr(signal, signame))  # the handler runs before the next bytecode
        out = update()
        finished.append(1)
        return out

    monkeypatch.setattr(trainer.lanes.td3, "update", interrupted_update)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}  # Ray, once started, has its own
    try:
        result = trainer.run()
    finally:
        trainer.close()
    assert {s: signal.getsignal(s) for s in handlers} == handlers, "the previous handlers are back"
    assert result.interrupted and len(started) == len(finished) == 3, "no update after the interrupt, none cut off"
    saved = load_checkpoint(Path(cfg.output_dir) / "latest.pt", kind=CHECKPOINT_KIND)
    assert saved["counters"]["td3_updates"] == 3 and saved["counters"]["frames"] < 100000


def test_wandb_offline_run_directory(tmp_path):
    cfg = smoke(tmp_path, "single", **{"logger.backend": "wandb", "logger.mode": "offline"})
    cfg.collector.total_frames = 200
    train(cfg)
    runs = list((Path(cfg.output_dir) / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and list(runs[0].glob("*.wandb")), "a real offline run that `wandb sync` can upload"


def test_non_finite_vae_updates_are_skipped_then_stop_training(tmp_path):
    trainer = Trainer(smoke(tmp_path, "stm", **{"eval.final_flights": 0}))
    try:
        trainer.run()
        before = {k: v.clone() for k, v in trainer.vae.state_dict().items()}
        depth = stored(trainer.buffer)[keys.DEPTH]
        depth.fill_(float("nan"))  # a poisoned batch: the loss is NaN
        trainer.lanes.vae.update()
        assert trainer.counters.vae_skipped == 1
        for k, v in trainer.vae.state_dict().items():
            assert torch.equal(v, before[k]), k  # the weights did not take the NaN step
        with pytest.raises(FloatingPointError, match=f"not finite for {MAX_SKIPPED_IN_A_ROW} updates in a row"):
            for _ in range(MAX_SKIPPED_IN_A_ROW):
                trainer.lanes.vae.update()
    finally:
        trainer.close()


def test_a_diverged_run_stops_and_keeps_its_last_good_checkpoint(tmp_path, monkeypatch):
    cfg = smoke(tmp_path, "single", **{"eval.final_flights": 0})
    cfg.collector.total_frames = 200
    train(cfg)
    latest = Path(cfg.output_dir) / "latest.pt"
    # no scheduled checkpoint while it diverges: what is on disk when it stops is what was there before
    resumed = dataclasses.replace(cfg, resume=True, checkpoint_every=100_000)
    resumed.collector = dataclasses.replace(cfg.collector, total_frames=5000)
    on_disk = {name: (latest.parent / name).read_bytes() for name in ("latest.pt", "previous.pt")}
    trainer = Trainer(resumed)
    nan = torch.tensor(float("nan"), requires_grad=True)
    monkeypatch.setattr(trainer.loss, "value_loss", lambda td: (nan * 1.0, {}))
    try:
        with pytest.raises(FloatingPointError, match="TD3 loss or its gradient was not finite for 50 updates in a row"):
            trainer.run()
    finally:
        trainer.close()
    assert trainer.counters.td3_skipped == 50 and trainer.counters.frames > 200
    # the run stopped without writing: latest.pt and previous.pt are the good ones it resumed from, byte for byte
    for name, data in on_disk.items():
        assert (latest.parent / name).read_bytes() == data, f"{name} was rewritten when the run diverged"
    data = load_checkpoint(latest, kind=CHECKPOINT_KIND)
    assert all(torch.isfinite(v).all() for v in data["actor"].values() if v.is_floating_point())


def _critic_state(trainer) -> list[torch.Tensor]:
    opt = trainer.optimizers["critic"]
    params = [p.detach().clone() for group in opt.param_groups for p in group["params"]]
    return params + [v.clone() for state in opt.state.values() for v in state.values() if torch.is_tensor(v)]


def test_a_non_finite_gradient_of_a_finite_loss_is_skipped(tmp_path):
    trainer = Trainer(smoke(tmp_path, "single", **{"eval.final_flights": 0, "eval.every_frames": 100_000}))
    try:
        trainer.run()  # fills the buffer; the optimizers hold their Adam moments
        param = trainer.optimizers["critic"].param_groups[0]["params"][0]
        param.register_hook(lambda grad: torch.full_like(grad, float("inf")))  # the loss itself stays finite
        before, skipped = _critic_state(trainer), trainer.counters.td3_skipped
        out = trainer.lanes.td3.update()
        assert torch.isfinite(out["loss_qvalue"]) and trainer.counters.td3_skipped == skipped + 1
        for was, now in zip(before, _critic_state(trainer), strict=True):
            assert torch.equal(was, now), "the critic's weights and Adam moments did not take the inf step"
        assert all(p.grad is None or not p.grad.any() for p in trainer.optimizers["critic"].param_groups[0]["params"])
        with pytest.raises(FloatingPointError, match="TD3 loss or its gradient was not finite for 50 updates in a row"):
            for _ in range(MAX_SKIPPED_IN_A_ROW):
                trainer.lanes.td3.update()
    finally:
        trainer.close()


def test_a_non_finite_optimizer_state_is_never_saved(tmp_path):
    trainer = Trainer(smoke(tmp_path, "single", **{"eval.final_flights": 0, "eval.every_frames": 100_000}))
    try:
        trainer.run()
        latest = Path(trainer.out) / "latest.pt"
        before = latest.read_bytes()
        (state, *_) = trainer.optimizers["critic"].state.values()
        state["exp_avg_sq"].view(-1)[0] = float("inf")  # an Adam moment that overflowed; the weights are finite
        with pytest.raises(
            FloatingPointError, match=r"critic_opt state 'exp_avg_sq' of parameter 0 is not finite at 300 frames"
        ):
            trainer.save()
        assert latest.read_bytes() == before
    finally:
        trainer.close()


def test_keep_previous_without_hard_links_copies_durably(tmp_path, monkeypatch):
    from torchrl_vaenav.training.run_checkpoint import keep_previous

    def no_links(src, dst):
        raise OSError("hard links are not supported here")

    monkeypatch.setattr(os, "link", no_links)
    latest, previous = tmp_path / "latest.pt", tmp_path / "previous.pt"
    latest.write_bytes(b"checkpoint")
    flushed = record_fsyncs(monkeypatch)
    keep_previous(latest, previous)
    assert previous.read_bytes() == b"checkpoint" and durable(previous, flushed)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest.pt", "previous.pt"]


def _strict_json(text: str):
    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_summary_json_is_valid_json_before_any_evaluation(tmp_path):
    trainer = Trainer(smoke(tmp_path, "single"))
    try:
        trainer._finish(interrupted=True)  # stopped before its first evaluation: no best score yet
    finally:
        trainer.close()
    summary = _strict_json((Path(trainer.out) / "summary.json").read_text())
    assert summary["counters"]["best_eval"] is None and summary["interrupted"] is True


def test_non_finite_weights_are_never_saved(tmp_path):
    trainer = Trainer(smoke(tmp_path, "single"))
    try:
        trainer.save()
        before = (Path(trainer.out) / "latest.pt").read_bytes()
        with torch.no_grad():
            next(trainer.actor.parameters()).fill_(float("nan"))
        with pytest.raises(FloatingPointError, match="actor weight .* is not finite at 0 frames: the run diverged"):
            trainer.save()
        assert (Path(trainer.out) / "latest.pt").read_bytes() == before
    finally:
        trainer.close()


def test_resume_falls_back_to_the_previous_checkpoint(tmp_path):
    cfg = smoke(tmp_path, "single", **{"eval.final_flights": 0})
    cfg.collector.total_frames = 200
    train(cfg)
    out = Path(cfg.output_dir)
    assert (out / "previous.pt").is_file(), "the checkpoint latest.pt replaced stays beside it"
    # a checkpoint written mid-run counts the training time so far (a run resumed from it keeps its rates)
    mid, last = (load_checkpoint(out / n, kind=CHECKPOINT_KIND)["counters"] for n in ("previous.pt", "latest.pt"))
    assert mid["frames"] < last["frames"]
    assert 0 < mid["train_seconds"] < last["train_seconds"]
    data = bytearray((out / "latest.pt").read_bytes())
    data[len(data) // 2] ^= 0xFF  # a flipped byte: latest.pt fails its digest
    (out / "latest.pt").write_bytes(bytes(data))
    with pytest.warns(UserWarning, match="resuming from .*previous.pt instead"):
        trainer = Trainer(dataclasses.replace(cfg, resume=True))
    try:
        assert trainer.counters.frames > 0
        good = (out / "previous.pt").read_bytes()
        trainer.save()  # the broken latest.pt is replaced, and never kept as previous.pt
        assert (out / "previous.pt").read_bytes() == good
        assert load_checkpoint(out / "latest.pt", kind=CHECKPOINT_KIND)["counters"]["frames"] == trainer.counters.frames
        trainer.counters.frames += 100
        trainer.save()  # from here on, saves rotate as before
        assert (out / "previous.pt").read_bytes() != good
    finally:
        trainer.close()


def test_concurrent_vae_updates_repeat_exactly(tmp_path):
    """The VAE lane draws from its own generator: two seeded runs with vae.concurrent end with the same weights."""
    weights = []
    for run in ("a", "b"):
        cfg = smoke(tmp_path / run, "stm", **{"eval.final_flights": 0, "vae.concurrent": True})
        trainer = Trainer(cfg)
        result = trainer.run()
        trainer.close()
        assert result.counters.vae_updates > cfg.vae.warmup_updates  # updates ran beside TD3's
        weights.append({**trainer.vae.state_dict(), **trainer.actor.state_dict()})
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_concurrent_vae_updates_leave_the_process_modes_as_they_were(tmp_path):
    """TorchRL's LossModule.forward sets the exploration and recurrent modes for the whole process and restores
    them on exit; the VAE lane computes its loss without them (VAELoss.compute), so the TD3 updates beside it are
    the only thread that sets them and a run leaves them as it found them. (Before, the two lanes' entries and
    exits interleaved and left ExplorationType.DETERMINISTIC set after a run: the next collector built in the
    process then drew one random number less while it checked its policy, and a second seeded run in the same
    process trained differently from the first.)"""
    from torchrl.envs.utils import exploration_type, set_exploration_type
    from torchrl.modules.tensordict_module.rnn import recurrent_mode, set_recurrent_mode

    cfg = smoke(tmp_path, "stm", **{"eval.final_flights": 0, "vae.concurrent": True, "optim.utd_ratio": 1.0})
    trainer = Trainer(cfg)
    with set_exploration_type(None), set_recurrent_mode(None):  # the process's modes unset, whatever ran before
        result = trainer.run()
        after = exploration_type(), recurrent_mode()
    trainer.close()
    assert result.counters.vae_updates > cfg.vae.warmup_updates
    assert after == (None, None)


def test_freezing_the_vae_refreshes_the_buffer_once_the_updates_are_done(tmp_path, monkeypatch):
    cfg = smoke(tmp_path, "stm", **{"eval.final_flights": 0, "vae.freeze_after": 4, "vae.concurrent": True})
    trainer = Trainer(cfg)
    refreshed_at = []
    refresh = trainer.lanes.vae.refresh
    monkeypatch.setattr(
        trainer.lanes.vae, "refresh", lambda: (refreshed_at.append(trainer.counters.vae_updates), refresh())
    )
    result = trainer.run()
    trainer.close()
    # the warm-up (2 updates) ends with a refresh; the batch that passes 4 updates freezes the VAE and refreshes
    assert refreshed_at[0] == cfg.vae.warmup_updates and len(refreshed_at) == 2 and refreshed_at[1] >= 4
    assert result.counters.vae_updates == refreshed_at[1], "no VAE update after the freeze"


@pytest.mark.parametrize("warmup", [0, 2])
def test_concurrent_vae_updates_wait_only_for_a_warm_up(tmp_path, monkeypatch, warmup):
    """With vae.concurrent, the batch that runs the VAE's warm-up runs its VAE updates before the TD3 updates on this
    thread; every other batch, and with no warm-up every batch, runs them in the VAE lane."""
    import threading

    cfg = smoke(tmp_path, "stm", **{"eval.final_flights": 0, "vae.concurrent": True, "vae.warmup_updates": warmup})
    trainer = Trainer(cfg)
    threads = []
    phase = trainer.lanes.vae.phase
    monkeypatch.setattr(
        trainer.lanes.vae, "phase", lambda *a: (threads.append(threading.current_thread().name), phase(*a))[1]
    )
    result = trainer.run()
    trainer.close()
    assert len(threads) >= 2 and result.counters.vae_updates > warmup
    lane = [name.startswith("vae-updates") for name in threads]
    assert lane == [warmup == 0] + [True] * (len(threads) - 1), threads


def test_train_recipe_writes_valid_json_before_any_evaluation(tmp_path, monkeypatch):
    """result.json of a run that finished without an evaluation: ``best_eval`` is null, not ``-Infinity``."""
    import inspect

    from hydra import compose, initialize_config_dir
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from torchrl_vaenav.training.bookkeeping import Counters, Timing, TrainResult

    sys.path.insert(0, str(ROOT / "recipes"))
    try:
        import train as recipe
    finally:
        sys.path.pop(0)
    out = tmp_path / "run"
    finished = TrainResult(out, Counters(frames=400), Timing(), None, None)
    monkeypatch.setattr(recipe, "train", lambda cfg: finished)
    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base="1.3"):
        cfg = compose("train", overrides=["preset=smoke", f"output_dir={out}"], return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)  # what @hydra.main does: ${hydra:...} resolves
    with open_dict(cfg):
        del cfg["hydra"]
    inspect.unwrap(recipe.main)(cfg)  # the recipe's main, without Hydra's command-line wrapper
    result = _strict_json((out / "result.json").read_text())
    assert result["counters"]["best_eval"] is None and result["counters"]["frames"] == 400
