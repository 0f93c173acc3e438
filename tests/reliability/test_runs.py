"""Short versions of the reliability runs (the full ones: python -m torchrl_vaenav.reliability ...)."""

import fnmatch
import os
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import open_dict
from smoke import smoke

from torchrl_vaenav.agent_io import load_agent
from torchrl_vaenav.checkpoint import save_checkpoint, write_dir_atomic
from torchrl_vaenav.evaluation import fly_policy, fly_reference
from torchrl_vaenav.reliability.kill import (
    FULL_EVAL_EVERY,
    WRITES,
    KillReport,
    _command,
    _compare_updates,
    _write_target,
)
from torchrl_vaenav.reliability.kill import run as kill_trials
from torchrl_vaenav.reliability.parallel import killed_worker
from torchrl_vaenav.reliability.soak import run as soak
from torchrl_vaenav.training import train
from torchrl_vaenav.training.buffer import DUMP_PREFIX

ROOT = Path(__file__).resolve().parents[2]


def test_killed_parallel_worker_gives_a_clear_error():
    result = killed_worker()
    assert result["error"] is not None and "worker 1" in result["error"]
    assert result["seconds_to_error"] < 30


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_kill_trials_short(tmp_path):
    # 3 kills, the 2nd waiting for a checkpoint write; then the checks of the full run
    report = kill_trials(
        tmp_path / "kill",
        trials=3,
        total_frames=1500,
        write_every=2,
        kill_window=(6.0, 10.0),
        compare_after_resumes=False,
    )
    assert report.problems == [] and not report.data_lost
    assert report.corrupt_checkpoints == 0 and report.csv_gaps == 0 and report.csv_duplicates == 0
    assert report.final_frames == 1500 and report.csv_rows == 15
    assert report.trials >= 1
    if report.compared_at_frames is not None:  # a checkpoint written before any resume is reproducible
        assert report.max_weight_difference == 0.0


def _composed(cmd: list[str]) -> dict:
    """The configuration a kill trial's command gives the recipe (``recipes/train.py``'s Hydra composition and
    checks, as the killed process runs them), flattened to ``{"optim.gamma": 0.99, ...}``."""
    sys.path.insert(0, str(ROOT / "recipes"))
    try:
        from train import to_config
    finally:
        sys.path.pop(0)
    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base="1.3"):
        cfg = compose("train", overrides=cmd[2:], return_hydra_config=True)  # less the interpreter and the script
        HydraConfig.instance().set_config(cfg)
        with open_dict(cfg):
            del cfg["hydra"]
        return _flat(to_config(cfg).to_dict())


def _flat(data: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in data.items():
        out.update(_flat(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}": value})
    return out


def test_full_kill_trials_run_the_defaults_with_wandb_and_evaluation(tmp_path, monkeypatch):
    """--full: TrainConfig's sizes (no smoke preset), the wandb logger offline and the periodic evaluation on,
    and the kills that wait for a write take in the best.pt writes that the evaluations cause. Checked on the
    configuration the commands give the recipe, and on the temporary names the writes make (what a kill waits for)."""
    defaults = _composed(["python", "train.py"])
    full = _composed(_command(tmp_path, 8000, resume=True, seed=0, model="stm", full=True))
    smoke = _composed(_command(tmp_path, 8000, resume=True, seed=0, model="stm"))
    # the run's identity, budget and schedules differ from the recipe's defaults; no size does (networks, buffer,
    # batches, VAE, optimiser, env)
    schedule = {"output_dir", "resume", "seed", "model.name", "progress", "checkpoint_every"}
    schedule |= {"collector.total_frames", "collector.frames_per_batch", "eval.every_frames", "eval.flights"}
    schedule |= {"eval.final_flights", "logger.backend", "logger.mode"}
    assert {k for k in full if full[k] != defaults[k]} <= schedule
    assert {k for k in smoke if smoke[k] != defaults[k]} - schedule, "the smoke preset changes sizes: the check sees it"
    assert (full["logger.backend"], full["logger.mode"]) == ("wandb", "offline")
    assert full["eval.flights"] >= 1 and full["eval.every_frames"] == FULL_EVAL_EVERY < full["collector.total_frames"]
    assert [_write_target(n, full=True) for n in range(4)] == ["dump", "latest", "best", "dump"]
    assert [_write_target(n) for n in range(3)] == ["dump", "latest", "dump"]
    assert [_write_target(n, ("replay_buffer.checkpoint=false",)) for n in range(2)] == ["latest", "latest"]
    # each write a kill waits for shows the temporary name the kill polls for
    renamed, real_replace, real_rename = [], os.replace, os.rename
    monkeypatch.setattr(os, "replace", lambda a, b: (renamed.append(Path(a).name), real_replace(a, b))[1])
    monkeypatch.setattr(os, "rename", lambda a, b: (renamed.append(Path(a).name), real_rename(a, b))[1])
    save_checkpoint(tmp_path / "latest.pt", {}, kind="test")
    save_checkpoint(tmp_path / "best.pt", {}, kind="test")
    write_dir_atomic(tmp_path / f"{DUMP_PREFIX}1000-0a1b", lambda tmp: None)
    for target, name in zip(["latest", "best", "dump"], renamed, strict=True):
        assert fnmatch.fnmatch(name, WRITES[target][0]), f"a kill {WRITES[target][1]} polls for a name never made"


def _run_dir(path, loss_steps):
    scalars = path / "csv" / "scalars" / "train"
    scalars.mkdir(parents=True)
    (scalars / "loss_qvalue.csv").write_text("".join(f"{s},0.5\n" for s in loss_steps))
    return path


def test_update_counts_are_compared_within_one_batch(tmp_path):
    """The kill harness's bar: a resumed run's TD3/VAE update counts and buffer size within one collector batch
    of an uninterrupted run's, and a TD3 loss point wherever the uninterrupted run has one."""

    def ckpt(td3, vae, size):
        return {"counters": {"td3_updates": td3, "vae_updates": vae}, "replay_buffer": {"length": size}}

    reference = _run_dir(tmp_path / "reference", range(200, 1001, 100))
    report = KillReport()
    _compare_updates(
        ckpt(800, 82, 1000), ckpt(800, 82, 1000), _run_dir(tmp_path / "a", range(200, 1001, 100)), reference, report
    )
    assert report.problems == [] and report.loss_curve_points_missing == 0
    # a resume that refilled its buffer: 200 frames without updates, and without the buffer's older transitions
    report = KillReport()
    refilled = _run_dir(tmp_path / "b", [200, 300, 600, 700, 800, 900, 1000])
    _compare_updates(ckpt(600, 62, 1000), ckpt(800, 82, 1000), refilled, reference, report)
    assert report.td3_updates == 600 and report.reference_td3_updates == 800
    lacks = "the TD3 loss curve lacks 2 points the uninterrupted run has"
    assert [p.split(":")[0] for p in report.problems] == ["TD3 updates", "VAE updates", lacks]
    report = KillReport()
    _compare_updates({**ckpt(800, 82, 0), "replay_buffer": None}, ckpt(800, 82, 1000), reference, reference, report)
    assert report.buffer_size is None and report.problems[0].startswith("replay buffer size: None")


@pytest.mark.slow
def test_soak_short():
    report = soak(frames=3000, capacity=500, utd_ratio=0.2)
    assert report.frames == 3000 and report.td3_updates > 400
    assert abs(report.growth) < 0.10, report.samples


def test_same_seed_same_evaluation(tmp_path):
    train(smoke(tmp_path, "stm"))
    agent = load_agent(tmp_path / "stm" / "latest.pt")
    seeds = [20_000, 20_001, 20_002]
    flights = []
    for _ in range(2):
        env = agent.make_env(seed=0, layout="rearranged")
        flights.append(fly_policy(env, agent.actor, seeds, progress=False))
        env.close()
    assert flights[0] == flights[1]
    assert fly_reference("random", seeds, layout_seed=5, progress=False) == fly_reference(
        "random", seeds, layout_seed=5, progress=False
    )
