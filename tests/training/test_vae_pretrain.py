import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from durable import durable, inode, record_fsyncs
from tensordict import TensorDict

from torchrl_vaenav import keys
from torchrl_vaenav.checkpoint import load_vae
from torchrl_vaenav.keys import AHEAD, NEXT_OBSTACLE
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.sim.layouts import make_layout
from torchrl_vaenav.training import collect_frames, depth_error_by_obstacle, depth_figure, fit_vae

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def frames():
    return collect_frames(120, seed=0, progress=False)


def test_collect_frames(frames):
    assert frames[keys.PIXELS].shape == (120, 3, 72, 178) and frames[keys.PIXELS].dtype == torch.uint8
    assert frames[keys.DEPTH].shape == (120, 1, 72, 178)
    assert 0 <= frames[keys.DEPTH].min() and frames[keys.DEPTH].max() <= 1
    assert set(frames[NEXT_OBSTACLE].tolist()) <= set(range(10))
    assert (frames[AHEAD][frames[NEXT_OBSTACLE] > 0] > -1.0).all()


def test_collect_frames_flies_one_fixed_random_corridor_with_a_layout_seed():
    first = make_layout("random", np.random.default_rng(3002)).order[0]
    a = collect_frames(6, layout="random", layout_seed=3002, seed=0, progress=False)
    b = collect_frames(6, layout="random", layout_seed=3002, seed=1, progress=False)  # other start noise, same corridor
    assert a[NEXT_OBSTACLE].tolist() == [first] * 6 == b[NEXT_OBSTACLE].tolist()
    assert torch.equal(
        a[keys.PIXELS], collect_frames(6, layout="random", layout_seed=3002, seed=0, progress=False)[keys.PIXELS]
    )


def test_fit_lowers_the_loss_and_reports_per_obstacle(frames, tmp_path):
    torch.manual_seed(0)
    vae = ConvVAE()
    result = fit_vae(vae, frames, updates=40, batch_size=16, lr=2e-3, progress=False)
    assert len(result.losses) == 40
    assert sum(result.losses[-5:]) < 0.75 * sum(result.losses[:5])
    errors = depth_error_by_obstacle(vae, frames)
    assert errors and all(v["frames"] > 0 and v["depth_error_m"] >= 0 for v in errors.values())
    depth_figure(vae, frames, tmp_path / "fig.png")
    assert (tmp_path / "fig.png").stat().st_size > 1000


def test_fit_rejects_bad_budgets(frames):
    with pytest.raises(ValueError, match="exceeds the 120 frames"):
        fit_vae(ConvVAE(), frames, updates=1, batch_size=500, progress=False)
    with pytest.raises(ValueError, match="must be positive"):
        fit_vae(ConvVAE(), frames, updates=0, progress=False)


@pytest.mark.slow
def test_fit_vae_recipe(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "recipes/fit_vae.py",
            "--frames",
            "64",
            "--updates",
            "3",
            "--batch-size",
            "8",
            "--layout",
            "train",
            "random",
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "| obstacle | frames | depth error before (m) | depth error after (m) |" in out.stdout
    for name in ("vae.pt", "depth_by_obstacle.png", "depth_by_obstacle.md", "losses.csv"):
        assert (tmp_path / name).exists(), name
    # the table names the whole command that made it, defaults included
    table_md = (tmp_path / "depth_by_obstacle.md").read_text()
    assert "--frames 64 --updates 3 --batch-size 8 --lr " in table_md
    assert "--layout train random --action-noise 0.5 --poses flights --seed 0`" in table_md
    assert isinstance(load_vae(tmp_path / "vae.pt"), ConvVAE)
    # recipes/vae_depth.py scores it (and compares it with others) on shared held-out frames
    table = tmp_path / "depth.md"
    args = [str(tmp_path / "vae.pt"), "--frames", "24", "--layouts", "train", "--mirror", "--out", str(table)]
    depth = subprocess.run(
        [sys.executable, "recipes/vae_depth.py", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert depth.returncode == 0, depth.stderr
    row = next(line for line in table.read_text().splitlines() if line.startswith("| train |"))
    assert row.startswith(f"| train | {tmp_path / 'vae.pt'} | ") and row.endswith("(24) |")
    rows = table.read_text().splitlines()
    mirrored = next(line for line in rows if line.startswith("| train, mirrored |"))
    assert mirrored.endswith("(24) |") and mirrored != row.replace("| train |", "| train, mirrored |")
    # a fixed random corridor (random-3002: texture style 1) is named with its texture style
    args = [str(tmp_path / "vae.pt"), "--frames", "8", "--layouts", "random-3002"]
    fixed = subprocess.run([sys.executable, "recipes/vae_depth.py", *args], cwd=ROOT, capture_output=True, text=True)
    assert fixed.returncode == 0 and f"| random-3002 (texture 1) | {tmp_path / 'vae.pt'} | " in fixed.stdout, fixed
    for bad, message in (
        (["--layouts", "maze"], "--layouts: unknown test corridor 'maze': unknown layout 'maze'"),
        (["--layouts", "random-x"], "--layouts: unknown test corridor 'random-x'"),
        (["--frames", "0"], "--frames must be at least 1"),
        (["--depth-range", "0"], "--depth-range must lie in"),
        ([str(tmp_path / "losses.csv")], "losses.csv: checkpoint"),
    ):
        out = subprocess.run(
            [sys.executable, "recipes/vae_depth.py", str(tmp_path / "vae.pt"), *bad],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert out.returncode == 2 and message in out.stderr, (bad, out.stderr)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (["--frames", "4", "--batch-size", "8"], "--batch-size 8 exceeds --frames 4"),
        (["--layout", "train", "maze"], "--layout: unknown layout 'maze'"),
        (["--frames", "2", "--batch-size", "1", "--layout", "train", "random", "shuffled"], "--frames 2 is fewer"),
        (["--depth-range", "12"], "--depth-range must lie in (0, 10] m"),
    ],
)
def test_fit_vae_recipe_rejects_bad_input(tmp_path, bad, message):
    out = subprocess.run(
        [sys.executable, "recipes/fit_vae.py", *bad, "--out", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and message in out.stderr, out.stderr
    assert not (tmp_path / "vae.pt").exists()


def test_fit_vae_splits_frames_over_layouts():
    spec = importlib.util.spec_from_file_location("fit_vae_recipe", ROOT / "recipes" / "fit_vae.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    calls = []

    def collect(frames, *, layout, seed):
        calls.append((frames, layout, seed))
        return TensorDict({"layout": torch.full((frames,), len(calls))}, batch_size=[frames])

    frames = recipe._split_over_layouts(collect, 7, ["random", "train", "shuffled"], seed=3)
    assert calls == [(3, "random", 3), (2, "train", 3), (2, "shuffled", 3)]
    assert frames["layout"].tolist() == [1, 1, 1, 2, 2, 3, 3]


def test_fit_vae_recipe_writes_its_outputs_atomically_and_durably(frames, tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("fit_vae_recipe", ROOT / "recipes" / "fit_vae.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    monkeypatch.setattr(recipe, "_split_over_layouts", lambda collect, n, layouts, *, seed: frames[:n])
    outputs = ("vae.pt", "depth_by_obstacle.png", "depth_by_obstacle.md", "losses.csv")
    for name in outputs:  # a run before this one's: each is replaced by a rename, never rewritten in place
        (tmp_path / name).write_text("old")
    before = {name: inode(tmp_path / name) for name in outputs}
    flushed = record_fsyncs(monkeypatch)
    assert recipe.main(["--frames", "32", "--updates", "1", "--batch-size", "8", "--out", str(tmp_path)]) == 0
    for name in outputs:
        assert inode(tmp_path / name) != before[name] and durable(tmp_path / name, flushed), name
    assert (tmp_path / "losses.csv").read_text().splitlines()[0] == "update,loss,depth_error_m"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(outputs), "no temporary file is left behind"
