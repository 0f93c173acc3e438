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


def test_the_corridor_sets_table_means_each_corridor_once_and_gives_the_spread():
    import importlib.util

    spec = importlib.util.spec_from_file_location("evaluate_recipe", ROOT / "recipes" / "evaluate.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)

    def summary(finish, flights, distance, eq2, side):
        return {"flights": flights, "success_rate": finish, "average_distance_m": distance,
                "average_avoidance_rate": eq2, "side_collisions": side}  # fmt: skip

    # corridors of unequal flights: each counts once in the mean, whatever its flights
    by_policy = {"a": [summary(0.0, 2, 10.0, 0.5, 1), summary(0.5, 4, 20.0, 0.7, 0), summary(1.0, 2, 36.0, 1.0, 2)]}
    corridors = [f"random-{n}" for n in range(7, 12)]
    table = recipe.corridors_table(by_policy, corridors[:3], 2)
    assert table.startswith("### 3 corridors (random-7, random-8, random-9), 2 flights each\n")
    assert "| a | 50.0% | 22.0 | 73.3% | 3 | 0% / 100% | 1 of 3 |" in table
    assert recipe.corridors_table(by_policy, corridors, 2).startswith("### 5 corridors (random-7, ..., random-11)")
