"""Bad values and files stop recipes/evaluate.py and recipes/export.py with exit code 2 and one line."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def run(script, *args):
    out = subprocess.run(
        [sys.executable, f"recipes/{script}", *map(str, args)], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    # pybullet's C extension prints its build time when imported; everything else is the one error line
    lines = [line for line in out.stderr.strip().splitlines() if not line.startswith("pybullet build time")]
    return out.returncode, lines


@pytest.mark.parametrize(
    ("script", "args", "message"),
    [
        ("evaluate.py", ["--reference", "--seed", "-1"], "error: --seed must be a non-negative integer, got -1"),
        ("evaluate.py", ["--reference", "--layout", "random", "--layout-seed", "-3"], "error: --layout-seed must be"),
        ("evaluate.py", ["--reference", "--layout", "²"], "error: --layout: unknown layout '²'; accepted: one of"),
        ("evaluate.py", ["--reference", "--layout", "random"], "error: --layout random needs --layout-seed"),
        ("evaluate.py", ["--reference", "--flights", "0"], "error: --flights must be at least 1, got 0"),
        ("evaluate.py", [], "error: give at least one checkpoint or --reference"),
        (
            "evaluate.py",
            ["--reference", "--corridors", "random-5..3"],
            "error: --corridors: the range 'random-5..3' runs",
        ),
        (
            "evaluate.py",
            ["--reference", "--corridors", "random"],
            "error: --corridors: test corridor 'random' is drawn",
        ),
        (
            "evaluate.py",
            ["--reference", "--corridors", "train", "--layout", "train"],
            "error: --corridors names the corridors itself: give it or --layout / --layout-seed, not both",
        ),
        (
            "evaluate.py",
            ["--reference", "--corridors", "random-3..5", "random-4"],
            "error: --corridors names a corridor twice: random-3..5 random-4",
        ),
        ("evaluate.py", ["{tmp}/nope.pt"], "error: checkpoint {tmp}/nope.pt does not exist"),
        ("export.py", ["{tmp}/nope.pt"], "error: checkpoint {tmp}/nope.pt does not exist"),
        ("export.py", ["{tmp}/nope.pt", "--check-frames", "-1"], "error: --check-frames must be a non-negative"),
    ],
)
def test_one_line_and_exit_code_2(tmp_path, script, args, message):
    code, lines = run(script, *(a.format(tmp=tmp_path) for a in args))
    assert code == 2 and len(lines) == 1 and lines[0].startswith(message.format(tmp=tmp_path)), lines
