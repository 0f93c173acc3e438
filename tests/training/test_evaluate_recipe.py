import subprocess
import sys
from pathlib import Path

from test_td3 import smoke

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
