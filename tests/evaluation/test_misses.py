"""Which way the stopped flights missed (torchrl_vaenav.evaluation.misses, recipes/misses.py), on hand-placed ends."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from torchrl_vaenav.evaluation.misses import corridor_table, miss_counts, miss_side, miss_table, pooled_misses
from torchrl_vaenav.evaluation.records import FlightRecord, records_to_json
from torchrl_vaenav.sim.layouts import make_layout

ROOT = Path(__file__).resolve().parents[2]
TRAIN = make_layout("train")


def obstacle(oid, layout=TRAIN):
    return next(o for o in layout.obstacles if o.id == oid)


@pytest.mark.parametrize(
    ("oid", "y", "z", "side"),
    [
        (3, 0.0, 1.6, "too low"),  # on the door's sill (z 0..1.4)
        (3, 0.0, 3.2, "too high"),  # under its lintel (z 3.4 up)
        (3, 0.45, 2.4, "too far left"),  # beside its +y jamb (y 0.6 up)
        (3, -0.45, 2.4, "too far right"),
        (9, 1.1, 3.7, "too high"),  # the off-centre door: opening y 0.5..1.7, z 2.0..3.8
        (9, 0.6, 2.9, "too far right"),  # beside its -y jamb (y up to 0.5)
        (8, 0.0, 1.5, "too high"),  # under the hanging block (z 1.7 up)
        (8, -1.5, 2.5, "too far left"),  # off the block's -y face (y -1.4): drifted +y into it
        (7, 0.0, 1.4, "too high"),  # under the sphere (centre z 2.5, radius 1)
        (7, 1.1, 2.5, "too far right"),
        (6, 0.0, 3.0, "too low"),  # over the low wall (2.9 m high)
    ],
)
def test_the_face_of_the_part_a_flight_ended_at_says_which_way_it_was_off(oid, y, z, side):
    assert miss_side(obstacle(oid), y, z) == side


def test_a_shifted_obstacle_is_measured_where_it_stands():
    layout = make_layout("random", np.random.default_rng(1003))  # O9 shifted by +0.38 m: opening y 0.88..2.08
    o9 = obstacle(9, layout)
    assert o9.dy == pytest.approx(0.38, abs=0.01)
    assert miss_side(o9, 1.0, 2.15) == "too far right"  # 0.12 m from the shifted -y jamb, 0.15 m over the sill
    assert miss_side(obstacle(9), 1.0, 2.15) == "too low"  # unshifted, the jamb is 0.5 m away: the sill is nearest


def record(seed, passed, hit, y, z, layout=TRAIN):
    finished = passed == len(layout.obstacles)
    return FlightRecord(seed, layout.order, 4.0 * passed, passed, hit, False, 10, finished, y, z)


def test_the_counts_take_reached_and_stopped_per_obstacle_and_the_sides_of_the_stops():
    records = [
        record(1, 9, -1, None, None),  # finishes
        record(2, 2, 3, 0.0, 1.6),  # stopped by O3 (third), too low
        record(3, 2, 3, 0.0, 3.2),  # stopped by O3, too high
        record(4, 0, 0, 0.0, 0.1),  # hit the floor before O1: reached O1 only, no obstacle's stop
        record(5, 1, 2, None, None),  # stopped by O2, no end position kept
    ]
    counts = miss_counts(records, TRAIN)
    assert counts[1] == {"reached": 5, "stopped": 0, "too low": 0, "too high": 0, "too far left": 0, "too far right": 0}
    assert (
        counts[2]["reached"] == 4
        and counts[2]["stopped"] == 1
        and sum(counts[2][s] for s in ("too low", "too high", "too far left", "too far right")) == 0
    )
    assert counts[3] == {"reached": 3, "stopped": 2, "too low": 1, "too high": 1, "too far left": 0, "too far right": 0}
    assert counts[4]["reached"] == 1
    table = miss_table(counts)
    assert table[2 + 2] == "| O3 | 3 | 2 | 66.7% | 1 | 1 | 0 | 0 |", table


def test_records_of_another_order_are_refused():
    rearranged = make_layout("rearranged")
    with pytest.raises(ValueError, match=r"flew the order \[7, 5, 8"):
        miss_counts([record(1, 2, 8, 0.0, 1.5, layout=rearranged)], TRAIN)


def test_pooling_rebuilds_each_corridor_from_its_name():
    shifted = make_layout("random", np.random.default_rng(1003))
    pooled = pooled_misses(
        [("train", [record(1, 2, 3, 0.0, 1.6)]), ("random-1003", [record(2, 4, 9, 1.0, 2.15, shifted)])]
    )
    assert pooled[3]["too low"] == 1 and pooled[9]["too far right"] == 1
    # O1 is first in train and fourth in random-1003: both flights reached it; O8, first there, only the second
    assert pooled[1]["reached"] == 2 and pooled[8]["reached"] == 1


def test_the_corridor_rows_pool_the_runs_and_name_texture_order_and_shifts():
    shifted = make_layout("random", np.random.default_rng(1003))
    corridors = [
        ("random-1003", [record(1, 9, -1, None, None, shifted)]),
        ("random-1003", [record(2, 4, 9, 1.0, 2.1, shifted)]),
    ]
    rows = corridor_table(corridors)
    assert len(rows) == 3  # header, rule, one corridor
    assert rows[2].startswith(f"| random-1003 | {shifted.texture_style} | O8(+0.20) O7(+0.38) ")
    assert rows[2].endswith("| 2 | 50.0% |")
    assert corridor_table([("train", [record(1, 9, -1, None, None)])])[2] == (
        "| train | 0 | O1 O2 O3 O4 O5 O6 O7 O8 O9 | 1 | 100.0% |"
    )


def test_the_recipe_prints_the_table_and_refuses_a_pattern_that_matches_nothing(tmp_path):
    (tmp_path / "run" / "eval").mkdir(parents=True)
    records = {"p": [record(1, 2, 3, 0.0, 1.6), record(2, 9, -1, None, None)]}
    (tmp_path / "run" / "eval" / "train.records.json").write_text(records_to_json(records))
    cmd = [sys.executable, "recipes/misses.py", str(tmp_path / "run")]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert (
        "2 flights on 1 corridor(s) of 1 run(s)" in out.stdout
        and "| O3 | 2 | 1 | 50.0% | 1 | 0 | 0 | 0 |" in out.stdout
    )
    out = subprocess.run([*cmd, "--corridors", "random-*"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "error: no corridor matching 'random-*' in eval/" in out.stderr
    out = subprocess.run([*cmd, "--eval", "eval_best"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "has no eval_best/ folder of flight records" in out.stderr
