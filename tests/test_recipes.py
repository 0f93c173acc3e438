import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_fly_reference_recipe():
    out = subprocess.run(
        [sys.executable, "recipes/fly_reference.py", "--flights", "3", "--width", "32", "--height", "16"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "reference policy, train layout" in out.stdout
    assert "reference policy, rearranged layout" in out.stdout
    assert "| O7 | O5 | O8 | O9 | O2 | O1 | O6 | O4 | O3 |" in out.stdout


def test_fly_reference_rejects_zero_flights():
    out = subprocess.run(
        [sys.executable, "recipes/fly_reference.py", "--flights", "0"], cwd=ROOT, capture_output=True, text=True
    )
    assert out.returncode == 2 and "--flights must be at least 1" in out.stderr


def test_bench_cli_rejects_bad_values():
    out = subprocess.run(
        [sys.executable, "-m", "torchrl_vaenav.bench", "env", "--steps", "0"], cwd=ROOT, capture_output=True, text=True
    )
    assert out.returncode == 2 and "--steps must be at least 1" in out.stderr
    figure = subprocess.run(
        [sys.executable, "-m", "torchrl_vaenav.bench", "env", "--figure", "soak.svg"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert figure.returncode == 2 and "--figure must be a .png path" in figure.stderr
    batch = subprocess.run(
        [sys.executable, "-m", "torchrl_vaenav.bench", "train", "--batch-size", "256", "--init", "200"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert batch.returncode == 2 and "--init >= the TD3 batch (256)" in batch.stderr
    model = subprocess.run(
        [sys.executable, "-m", "torchrl_vaenav.bench", "update", "--model", "resnet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert (
        model.returncode == 2 and "--model must be one of ['single', 'continuous', 'stm', 'mobilenet']" in model.stderr
    )


@pytest.mark.parametrize("model", ["single", "stm"])
def test_bench_update_times_the_td3_update_and_its_parts(model):
    from torchrl_vaenav.bench.update import run

    out = run(model=model, batch=16, iters=1, repeats=1)
    assert out["model"] == model and out["batch_size"] == 16
    parts = ["ms_per_td3_update", "ms_value_loss_forward", "ms_value_loss_with_backward", "us_per_small_op"]
    assert all(out[k] > 0 for k in parts)
    assert ("ms_lstm_front_with_backward" in out) == (model == "stm")


def test_bench_vae_times_each_decoder_layer_by_each_method():
    from torchrl_vaenav.bench.vae import decoder_layers
    from torchrl_vaenav.models.deconv import METHODS
    from torchrl_vaenav.models.vae import DECODER_METHODS

    out = decoder_layers(repeats=1, batch=2)
    assert [layer["decoder_uses"] for layer in out.values()] == list(DECODER_METHODS)
    for layer in out.values():
        assert len(layer["ms_forward_backward"]) == 2 * len(METHODS)
        assert all(ms > 0 for ms in layer["ms_forward_backward"].values())


def test_env_soak_figure(tmp_path):
    from PIL import Image

    from torchrl_vaenav.bench.env import soak_figure

    result = {
        "soak_steps": 1000,
        "rss_growth_after_warmup_pct": 0.4,
        "machine": "2 CPU cores",
        "date": "2026-12-16",
        "rss_trace_steps_mb": [(0, 800.0), (100, 820.0), (550, 822.0), (1000, 823.3)],
    }
    with Image.open(soak_figure(result, tmp_path / "soak.png")) as img:
        assert img.size == (770, 352)


def test_bench_train_ref_runs_the_levers_in_this_checkout_only(tmp_path, monkeypatch):
    """`bench train --ref`: the reference gets the shared options only, never those left at None/False (an older
    checkout may not know them), and this checkout gets the levers under test as well."""
    import json
    import types

    from torchrl_vaenav.bench import train as bench_train

    (tmp_path / "torchrl_vaenav" / "bench").mkdir(parents=True)
    calls = []

    def fake_run(argv, cwd, **kwargs):
        calls.append((Path(cwd), argv))
        printed = {"env_frames_per_s": 10.0}
        if Path(cwd) == ROOT:  # this checkout's runs print their bound; the reference's may not
            printed.update(frames_per_s_bound=20.0, share_of_bound=0.5, core_seconds={"total": 160.0})
        return types.SimpleNamespace(returncode=0, stdout=json.dumps(printed), stderr="")

    monkeypatch.setattr(bench_train.subprocess, "run", fake_run)
    result = bench_train.compare(
        str(tmp_path),
        repeats=1,
        this_only=dict(compile=True, frozen_vae=None, workers=2, encode="worker"),
        model="stm",
        frames=10,
        batch_size=None,
    )
    (ref_dir, ref_argv), (here_dir, this_argv) = calls
    assert ref_dir == tmp_path and here_dir == ROOT
    assert ref_argv[3:] == ["train", "--model", "stm", "--frames", "10"]
    assert this_argv[3:] == [
        "train",
        "--model",
        "stm",
        "--frames",
        "10",
        "--compile",
        "--workers",
        "2",
        "--encode",
        "worker",
    ]
    assert result["this_only"] == {"compile": True, "workers": 2, "encode": "worker"}
    assert result["speedup_env_frames_per_s"] == 1.0
    assert result["runs"]["ref"] == [{"env_frames_per_s": 10.0}]
    assert result["runs"]["this"][0]["core_seconds"] == {"total": 160.0}
    assert result["median"]["this"]["share_of_bound"] == 0.5 and "share_of_bound" not in result["median"]["ref"]


def test_bench_train_compiles_for_every_thread_count_the_run_uses(monkeypatch):
    """`bench train --compile` warms the compiled losses with the process's threads and with one (the TD3 updates'
    count beside the concurrent VAE updates), so that no compilation falls in the timed run; the thread count is
    restored after."""
    import types

    import torch

    from torchrl_vaenav.bench import train as bench_train
    from torchrl_vaenav.config import TrainConfig
    from torchrl_vaenav.training.lanes import LANE_THREADS

    seen = []

    def loss(batch):
        seen.append(torch.get_num_threads())
        return (batch.sum(),)

    monkeypatch.setattr(bench_train, "synthetic_batch", lambda *a, **k: torch.ones(3, requires_grad=True))
    trainer = types.SimpleNamespace(
        cfg=TrainConfig(), device="cpu", loss=types.SimpleNamespace(value_loss=loss, actor_loss=loss), optimizers={}
    )
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        bench_train._compile(trainer)
        assert LANE_THREADS == 1 and seen == [2, 2, LANE_THREADS, LANE_THREADS]
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(threads)


def test_bench_train_core_bound_counts_a_core_per_env_and_per_lane():
    """`bench train`'s bound: collection counts one core per env collecting (no more than the cores), each lane's
    update seconds one core; the frames/s bound is the frames over the core-seconds spread on every core. No
    bound when the updates did not run in one-thread lanes (their core use is then unknown)."""
    from torchrl_vaenav.bench.train import core_bound

    seconds = {"collect": 8.55, "td3": 15.2, "vae": 18.3, "refresh": 0.0}
    two = core_bound(frames=1600, seconds=seconds, workers=2, cores=2, one_thread_lanes=True)
    assert two["core_seconds"] == {"collect": 17.1, "td3": 15.2, "vae": 18.3, "refresh": 0.0, "total": 50.6}
    assert two["frames_per_s_bound"] == 63.2  # 1600 frames / (50.6 core-s / 2 cores)
    one = core_bound(frames=1600, seconds=seconds, workers=1, cores=2, one_thread_lanes=True)
    assert one["core_seconds"]["collect"] == 8.6 and one["frames_per_s_bound"] == 76.1  # 1600 / (42.05 / 2)
    assert core_bound(frames=1600, seconds=seconds, workers=4, cores=2, one_thread_lanes=True) == two
    none = core_bound(frames=1600, seconds=seconds, workers=2, cores=2, one_thread_lanes=False)
    assert none["frames_per_s_bound"] is None and "one-thread concurrent lanes" in none["bound_note"]
