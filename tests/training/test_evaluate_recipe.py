import csv
import subprocess
import sys
from pathlib import Path

from PIL import Image
from smoke import smoke

from torchrl_vaenav.evaluation.records import records_from_json
from torchrl_vaenav.training import train

ROOT = Path(__file__).resolve().parents[2]


def evaluate(*args):
    return subprocess.run(
        [sys.executable, "recipes/evaluate.py", *map(str, args)], cwd=ROOT, capture_output=True, text=True, timeout=600
    )


def test_evaluate_checkpoint_and_reference(tmp_path):
    cfg = smoke(tmp_path, "single")
    cfg.collector.total_frames = 200
    train(cfg)
    out = evaluate(
        tmp_path / "single" / "latest.pt",
        "--reference",
        "--layout",
        "rearranged",
        "--flights",
        "2",
        "--out",
        tmp_path / "eval",
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "| reference (scripted) | " in out.stdout and "| single (single/latest.pt" in out.stdout
    assert "O7 avoided | O7 rate | O5 avoided" in out.stdout
    assert (tmp_path / "eval" / "rearranged.csv").read_text().startswith("policy,flights,O7_avoided")
    assert "#### Side collisions, rearranged layout (Table 10)" in out.stdout
    records = records_from_json((tmp_path / "eval" / "rearranged.records.json").read_text())
    assert [len(r) for r in records.values()] == [2, 2]
    assert all(r.layout == (7, 5, 8, 9, 2, 1, 6, 4, 3) for rs in records.values() for r in rs)
    # every flight keeps where it ended; a 200-frame policy fails, so the end figure is drawn
    assert all(-2.5 <= r.end_y <= 2.5 and 0.0 <= r.end_z <= 5.0 for rs in records.values() for r in rs)
    assert any(not r.success for rs in records.values() for r in rs)
    assert (tmp_path / "eval" / "rearranged.ends.png").stat().st_size > 0 and ".ends.png" in out.stdout

    # a set of corridors: each one written, then their mean per policy (each corridor once) and its spread
    out = evaluate(
        tmp_path / "single" / "latest.pt", "--corridors", "rearranged", "random-7..8", "--flights", "2",
        "--out", tmp_path / "set",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    shares = []
    for stem in ("rearranged", "random-7", "random-8"):
        with open(tmp_path / "set" / f"{stem}.csv", newline="") as f:
            (row,) = list(csv.DictReader(f))
        assert row["flights"] == "2"
        shares.append(float(row["success_rate"]))
    table = (tmp_path / "set" / "corridors.md").read_text()
    assert table.startswith("### 3 corridors (rearranged, random-7, random-8), 2 flights each")
    (line,) = [line for line in table.splitlines() if line.startswith("| single (single/latest.pt")]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[1] == f"{100 * sum(shares) / 3:.1f}%"
    assert cells[5] == f"{100 * min(shares):.0f}% / {100 * max(shares):.0f}%"
    assert cells[6] == f"{sum(s == 0 for s in shares)} of 3"
    assert "mean over 3 corridors: finish share" in out.stdout

    ckpt, gif = tmp_path / "single" / "latest.pt", tmp_path / "flight.gif"
    video = subprocess.run(
        [sys.executable, "recipes/fly_video.py", ckpt, "--max-steps", "6", "--out", gif],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert video.returncode == 0, video.stderr[-2000:]
    with Image.open(tmp_path / "flight.gif") as gif:
        frames = gif.n_frames
        # camera, VAE depth and true depth stacked at 2x (3 x 144 rows), the chase view beside them
        assert gif.size[1] == 432 and gif.size[0] > 356
    assert frames == int(video.stdout.split()[0]) and 1 <= frames <= 6


def test_reference_policy_meets_its_bar_through_the_recipe(tmp_path):
    # the scripted reference flies 100/100 train flights at full size (docs/environment.md); 8 here
    out = evaluate("--reference", "--flights", "8", "--out", tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    with open(tmp_path / "train.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert row["policy"] == "reference (scripted)" and row["flights"] == "8"
    assert float(row["success_rate"]) == 1.0 and float(row["average_avoidance_rate"]) == 1.0
    assert int(row["side_collisions"]) == 0 and float(row["average_distance_m"]) >= 35.9


def test_evaluate_bad_input(tmp_path):
    missing = evaluate(tmp_path / "nope.pt", "--flights", "1")
    assert missing.returncode == 2 and "does not exist" in missing.stderr
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00" * 100)
    out = evaluate(corrupt, "--flights", "1")
    assert out.returncode == 2 and "corrupt" in out.stderr
    out = evaluate("--reference", "--flights", "0")
    assert out.returncode == 2 and "--flights must be at least 1" in out.stderr
    out = evaluate("--reference", "--layout", "maze")
    assert out.returncode == 2 and "unknown layout 'maze'" in out.stderr
    out = subprocess.run(
        [sys.executable, "recipes/fly_video.py", tmp_path / "nope.pt", "--out", tmp_path / "f.mp4"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "--out must end in .gif" in out.stderr
