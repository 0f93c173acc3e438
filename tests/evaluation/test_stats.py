import json

import numpy as np
import pytest
import scipy.stats

from torchrl_vaenav.evaluation import FlightRecord, average_avoidance_rate
from torchrl_vaenav.evaluation.compare import comparison_markdown, write_comparison_csv
from torchrl_vaenav.evaluation.records import records_from_json, records_to_json
from torchrl_vaenav.evaluation.stats import equation_2, flight_intervals, seed_aggregate, seed_aggregates

LAYOUT = (1, 2, 3)


def rec(passed, distance=0.0, side=False, hit=1, seed=0):
    success = passed == len(LAYOUT)
    return FlightRecord(seed, LAYOUT, distance, passed, -1 if success else hit, side, 10, success)


def test_equation_2_from_counts_matches_the_records_version():
    rng = np.random.default_rng(3)
    for _ in range(20):
        passed = rng.integers(0, 4, size=rng.integers(1, 30))
        records = [rec(int(p)) for p in passed]
        assert equation_2(passed, 3) == pytest.approx(average_avoidance_rate(records, 3))


def test_flight_intervals_bracket_the_point_and_shrink_with_flights():
    rng = np.random.default_rng(0)
    few = [rec(int(p), float(d)) for p, d in zip(rng.integers(0, 4, 20), rng.uniform(0, 36, 20), strict=True)]
    many = few * 10
    ci_few, ci_many = flight_intervals(few, 3), flight_intervals(many, 3)
    for name in ("average_distance_m", "average_avoidance_rate", "success_rate", "side_collision_rate"):
        c = ci_few[name]
        assert c.low <= c.point <= c.high
        assert ci_many[name].point == pytest.approx(c.point)
    width = ci_few["average_distance_m"].high - ci_few["average_distance_m"].low
    assert 0 < ci_many["average_distance_m"].high - ci_many["average_distance_m"].low < width
    assert ci_few["average_avoidance_rate"].point == pytest.approx(average_avoidance_rate(few, 3))


def test_flight_intervals_of_identical_flights_have_no_width():
    ci = flight_intervals([rec(3, 36.0)] * 5, 3)
    assert ci["average_distance_m"].low == ci["average_distance_m"].high == 36.0
    with pytest.raises(ValueError, match="at least one flight"):
        flight_intervals([], 3)


def test_seed_aggregate_is_rliable_iqm_with_an_interval_inside_the_range():
    values = [0.2, 0.5, 0.55, 0.6, 0.9, 0.1, 0.7, 0.65]
    agg = seed_aggregate(values)
    assert agg.seeds == 8 and agg.values == tuple(values)
    assert agg.iqm.point == pytest.approx(scipy.stats.trim_mean(values, 0.25))
    assert agg.mean.point == pytest.approx(np.mean(values))
    assert min(values) <= agg.iqm.low < agg.iqm.point < agg.iqm.high <= max(values)
    one = seed_aggregate([0.4])
    assert one.iqm.low == one.iqm.high == one.iqm.point == 0.4
    with pytest.raises(ValueError, match="at least one value"):
        seed_aggregate([])
    with pytest.raises(ValueError, match="finite"):
        seed_aggregate([0.1, float("nan")])


def test_intervals_are_reproducible_for_a_seed_and_leave_numpy_global_rng_alone():
    values = np.random.RandomState(1).rand(50)
    np.random.seed(7)  # noqa: NPY002 (the global RNG is what rliable draws from)
    expected_next = np.random.rand()  # noqa: NPY002
    np.random.seed(7)  # noqa: NPY002
    a, b = seed_aggregate(values, reps=500), seed_aggregate(values, reps=500)
    assert np.random.rand() == expected_next  # noqa: NPY002 (the caller's global stream is untouched)
    assert (a.iqm.low, a.iqm.high) == (b.iqm.low, b.iqm.high)
    other = seed_aggregate(values, reps=500, seed=1)
    assert (other.iqm.low, other.iqm.high) != (a.iqm.low, a.iqm.high)


def test_seed_aggregates_name_the_missing_metric():
    out = seed_aggregates({"stm": [{"r": 0.5}, {"r": 0.7}]}, ["r"])
    assert out["stm"]["r"].mean.point == pytest.approx(0.6)
    with pytest.raises(KeyError, match="lacks \\['d'\\]"):
        seed_aggregates({"stm": [{"r": 0.5}]}, ["r", "d"])


def test_comparison_table_fixed_input(tmp_path):
    results = {
        "a": [rec(3, 36.0, seed=1), rec(1, 12.0, side=True, seed=2)],
        "b": [rec(0, 3.0, hit=0, seed=1), rec(0, 4.0, seed=2)],
    }
    text = comparison_markdown(results, title="train layout")
    lines = text.splitlines()
    assert lines[0] == "### train layout"
    assert lines[2].startswith("| policy | O1 avoided | O1 rate | O2 avoided |")
    assert lines[2].endswith(
        "| finish share [95% CI] | average distance (m) [95% CI] | average avoidance rate (Eq. 2) [95% CI] |"
    )
    # a: t = (2, 1, 1) -> R = (1, 0.5, 1) -> 83.3%, one flight of two finishes; b: nothing passed -> 0%
    assert lines[4].startswith("| a | 2 | 100.0% | 1 | 50.0% | 1 | 100.0% | 50.0% [")
    assert "| 24.0 [" in lines[4] and "| 83.3% [" in lines[4]
    assert lines[5].startswith(
        "| b | 0 | 0.0% | 0 | 0.0% | 0 | 0.0% | 0.0% [0.0, 0.0] | 3.5 [3.0, 4.0] | 0.0% [0.0, 0.0] |"
    )
    assert "#### Side collisions, train layout (Table 10)" in lines
    assert "| a | 1 | 1 | 100% | 50 [" in text and "| b | 2 | 0 | 0% | 0 [0, 0] |" in text
    path = write_comparison_csv(results, tmp_path / "t.csv")
    header, row_a, _ = path.read_text().splitlines()
    assert header.split(",")[-5:] == [
        "average_avoidance_rate_low",
        "average_avoidance_rate_high",
        "collisions",
        "side_collisions",
        "success_rate",
    ]
    assert row_a.startswith("a,2,2,1,1,1.0000,0.5000,1.0000,24.000,")


def test_records_round_trip_and_bad_fields():
    results = {"a": [rec(3, 36.0), rec(1, 12.5, side=True)]}
    assert records_from_json(records_to_json(results)) == results
    with pytest.raises(ValueError, match="not JSON"):
        records_from_json("{", source="x.json")
    bad = records_to_json(results).replace('"steps": 10', '"steps": "ten"', 1)
    with pytest.raises(ValueError, match="steps='ten' is not int"):
        records_from_json(bad)
    with pytest.raises(ValueError, match="has fields"):
        records_from_json('{"a": [{"seed": 1}]}')


def test_records_keep_end_positions_and_read_records_without_them():
    with_end = FlightRecord(0, LAYOUT, 7.0, 1, 2, False, 35, False, end_y=-0.5, end_z=1.25)
    assert records_from_json(records_to_json({"a": [with_end]})) == {"a": [with_end]}
    text = records_to_json({"a": [rec(1, 7.0)]})
    assert '"end_y": null' in text and records_from_json(text)["a"][0].end_y is None
    rows = json.loads(text)["a"]
    legacy = json.dumps({"a": [{k: v for k, v in row.items() if not k.startswith("end_")} for row in rows]})
    assert "end_y" not in legacy and records_from_json(legacy)["a"][0].end_z is None
    with pytest.raises(ValueError, match="end_z='high' is not float or null"):
        records_from_json(text.replace('"end_z": null', '"end_z": "high"'))
    with pytest.raises(ValueError, match="optionally"):
        records_from_json(text.replace('"end_z": null', '"end_x": 1.0'))
