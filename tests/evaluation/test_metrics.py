import pytest

from torchrl_vaenav.evaluation import (
    FlightRecord,
    average_avoidance_rate,
    average_distance,
    avoidance_rates,
    flight_table,
    side_collisions,
    times_avoided,
)


def rec(passed, distance=0.0, side=False, success=False, layout=(1, 2, 3)):
    return FlightRecord(0, layout, distance, passed, -1 if success else 1, side, 10, success)


def test_equation_2_by_hand():
    # 4 flights through 3 obstacles: passed 0, 1, 2 and 3 obstacles.
    records = [rec(0), rec(1), rec(2), rec(3, success=True)]
    assert times_avoided(records, 3) == [3, 2, 1]
    assert avoidance_rates(records, 3) == pytest.approx([3 / 4, 2 / 3, 1 / 2])
    assert average_avoidance_rate(records, 3) == pytest.approx((3 / 4 + 2 / 3 + 1 / 2) / 3)


def test_obstacle_never_reached_counts_zero():
    records = [rec(1), rec(1)]  # nobody passes obstacle 2, so nobody reaches obstacle 3
    assert times_avoided(records, 3) == [2, 0, 0]
    assert avoidance_rates(records, 3) == [1.0, 0.0, 0.0]
    assert average_avoidance_rate(records, 3) == pytest.approx(1 / 3)


def test_distance_and_side_collisions():
    records = [rec(0, 2.5, side=True), rec(1, 7.5), rec(3, 36.0, success=True)]
    assert average_distance(records) == pytest.approx(46 / 3)
    assert side_collisions(records) == 1


def test_no_records():
    with pytest.raises(ValueError, match="at least one flight"):
        average_distance([])


def test_flight_table_fixed_input():
    records = [rec(0, 2.5), rec(1, 7.5), rec(3, 36.0, success=True)]
    assert flight_table(records, title="t") == (
        "### t\n\n"
        "| | O1 | O2 | O3 |\n"
        "|---|---|---|---|\n"
        "| times avoided | 2 | 1 | 1 |\n"
        "| avoidance rate | 66.7% | 50.0% | 100.0% |\n\n"
        "flights 3 · finish share 33.3% · average distance 15.3 m · average avoidance rate (Eq. 2) 72.2% · "
        "side collisions 0\n"
    )


def test_flight_table_of_mixed_layouts_counts_by_position():
    records = [rec(1, layout=(1, 2, 3)), rec(3, success=True, layout=(3, 1, 2))]
    table = flight_table(records, title="random")
    assert "| | #1 | #2 | #3 |" in table and "| times avoided | 2 | 1 | 1 |" in table
