"""Short versions of the reliability runs (the full ones: python -m torchrl_vaenav.reliability ...)."""

import pytest
from smoke import smoke

from torchrl_vaenav.agent_io import load_agent
from torchrl_vaenav.evaluation import fly_policy, fly_reference
from torchrl_vaenav.reliability.kill import FULL_OVERRIDES, KillReport, _command, _compare_updates, _write_target
from torchrl_vaenav.reliability.kill import run as kill_trials
from torchrl_vaenav.reliability.parallel import killed_worker
from torchrl_vaenav.reliability.soak import run as soak
from torchrl_vaenav.training import train


def test_killed_parallel_worker_gives_a_clear_error():
    result = killed_worker()
    assert result["error"] is not None and "worker 1" in result["error"]
    assert result["seconds_to_error"] < 30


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


def test_full_kill_trials_run_the_defaults_with_wandb_and_evaluation(tmp_path):
    """--full: TrainConfig's sizes (no smoke preset), the wandb logger offline and the periodic evaluation on,
    and the kills that wait for a write take in the best.pt writes that the evaluations cause."""
    full = _command(tmp_path, 8000, resume=True, seed=0, model="stm", full=True)
    smoke = _command(tmp_path, 8000, resume=True, seed=0, model="stm")
    assert "preset=smoke" in smoke and "preset=smoke" not in full
    assert set(FULL_OVERRIDES) <= set(full) and "logger.backend=wandb" in full and "logger.mode=offline" in full
    assert not any(a.startswith("eval.every_frames=100000") for a in full)
    assert [_write_target(n, full=True) for n in range(4)] == ["dump", "latest", "best", "dump"]
    assert [_write_target(n) for n in range(3)] == ["dump", "latest", "dump"]
    assert [_write_target(n, ("replay_buffer.checkpoint=false",)) for n in range(2)] == ["latest", "latest"]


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
