import numpy as np
import pytest
from PIL import Image

from torchrl_vaenav.evaluation.figures import (
    DISTANCE,
    REWARD,
    depth_avoidance_figure,
    flight_ends_figure,
    seed_curves,
    short_groups,
    smoothing_note,
    training_curves,
)


def fake_run(root, name, steps, values):
    for scalar in (REWARD, DISTANCE):
        path = root / name / "csv" / "scalars" / f"{scalar}.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("".join(f"{s},{v}\n" for s, v in zip(steps, values, strict=True)))
    return root / name


def test_seed_curves_share_the_common_range(tmp_path):
    a = fake_run(tmp_path, "a", [0, 100, 200], [0.0, 1.0, 2.0])
    b = fake_run(tmp_path, "b", [50, 150, 300], [1.0, 1.0, 1.0])
    x, ys = seed_curves([a, b], REWARD, points=3)
    assert x.tolist() == [50.0, 125.0, 200.0]
    assert ys[0].tolist() == pytest.approx([0.5, 1.25, 2.0]) and ys[1].tolist() == [1.0, 1.0, 1.0]
    with pytest.raises(KeyError, match="no 'train/nothing' scalar"):
        seed_curves([a], "train/nothing")
    with pytest.raises(FileNotFoundError, match="no logged scalars"):
        seed_curves([tmp_path / "missing"], REWARD)


def test_training_curves_write_a_png(tmp_path):
    steps = np.arange(0, 2000, 100)
    runs = [fake_run(tmp_path, f"s{i}", steps, np.sin(steps / 300) + i) for i in range(3)]
    path = training_curves({"stm": runs, "single": runs[:1]}, tmp_path / "fig" / "c.png", footnote="cmd")
    with Image.open(path) as im:
        assert im.size == (1320, 462)  # one row: no model stops early
    with pytest.raises(ValueError, match="smooth must be at least 1"):
        training_curves({"stm": runs}, tmp_path / "x.png", smooth=0)


def test_short_runs_get_a_zoomed_row(tmp_path):
    long = [fake_run(tmp_path, f"l{i}", np.arange(0, 40_000, 400), np.linspace(0, 20, 100) + i) for i in range(2)]
    short = [fake_run(tmp_path, "s0", np.arange(0, 4_000, 400), np.ones(10))]
    assert short_groups({"stm": 39_600, "mobilenet": 3_600, "half": 20_000}) == ["mobilenet"]
    assert short_groups({"stm": 39_600, "single": 30_000}) == []
    path = training_curves({"stm": long, "mobilenet": short}, tmp_path / "c.png")
    with Image.open(path) as im:
        assert im.size == (1320, 924)  # a second row, over the first 3,600 frames


def test_smoothing_note_states_the_window():
    assert smoothing_note(5, 200) == (
        "smoothing: running mean over 5 of 200 grid points spanning each model's frames (2.5% of its range), "
        "per seed, before the mean"
    )
    assert smoothing_note(1, 200) == "no smoothing"


def test_depth_avoidance_figure_has_a_panel_per_obstacle(tmp_path):
    pairs = [("stm", o, 0.1 * o, 1.0 - 0.1 * o) for o in range(1, 10)] + [("single", 3, 0.5, 0.2)]
    with Image.open(depth_avoidance_figure(pairs, tmp_path / "nine.png", rho=-0.5)) as im:
        nine = im.size
    with Image.open(depth_avoidance_figure(pairs[:2], tmp_path / "two.png", rho=None)) as im:
        two = im.size
    assert nine == (round(110 * (3 * 3.1 + 0.4)), round(110 * (3 * 2.4 + 1.0)))
    assert two == (round(110 * (2 * 3.1 + 0.4)), round(110 * (2.4 + 1.0)))
    with pytest.raises(ValueError, match="no \\(run, obstacle\\) pairs"):
        depth_avoidance_figure([], tmp_path / "x.png", rho=None)


def test_obstacle_counts_by_slot():
    from torchrl_vaenav.evaluation.figures import obstacle_counts

    # flights that passed 0, 1, 1 and 3 of 3 obstacles: all reached O1; 3 passed O1 and reached O2 ...
    assert obstacle_counts([0, 1, 1, 3], slots=3) == {"reached": [4, 3, 1], "passed": [3, 1, 1]}
    assert obstacle_counts([], slots=2) == {"reached": [0, 0], "passed": [0, 0]}
    with pytest.raises(ValueError, match=r"obstacles passed must lie in \[0, 3\], got 0..4"):
        obstacle_counts([0, 4], slots=3)


def test_obstacle_progress_draws_a_png(tmp_path):
    from torchrl_vaenav.evaluation.figures import obstacle_progress

    path = obstacle_progress([0, 1, 2, 9, 9, 4] * 30, tmp_path / "o.png", slots=9, window=50)
    assert path.is_file() and path.stat().st_size > 1000
    with pytest.raises(ValueError, match="window must be at least 1 flight"):
        obstacle_progress([1], tmp_path / "x.png", slots=9, window=0)


def test_depth_avoidance_colours_follow_the_order_of_every_group(tmp_path):
    pairs = [("stm", 1, 0.3, 1.0)]
    with pytest.raises(ValueError, match=r"order must name every group of pairs; it lacks \['stm'\]"):
        depth_avoidance_figure(pairs, tmp_path / "x.png", rho=None, order=["single"])
    # stm second in the order: the cycle's second colour (orange), as in training_curves
    with Image.open(depth_avoidance_figure(pairs, tmp_path / "o.png", rho=None, order=["mobilenet", "stm"])) as im:
        pixels = np.asarray(im.convert("RGB")).reshape(-1, 3)
    orange = np.array([255, 127, 14])
    assert (np.abs(pixels.astype(int) - orange).sum(axis=1) < 40).sum() > 20


def test_flight_ends_figure_draws_the_slots_where_flights_ended(tmp_path):
    from torchrl_vaenav.evaluation.records import FlightRecord
    from torchrl_vaenav.sim.layouts import make_layout

    order = tuple(range(1, 10))
    records = [FlightRecord(i, order, 34.0, 8, 9 if i % 2 else 0, i == 3, 170, False, 1.0, 2.5) for i in range(6)]
    records += [FlightRecord(9, order, 7.0, 1, 2, False, 35, False, -1.0, 1.0)]
    records += [FlightRecord(10, order, 36.0, 9, -1, False, 180, True, 1.1, 3.0)]  # success: not drawn
    legacy = [FlightRecord(11, order, 7.0, 1, 2, False, 35, False)]  # no end position: skipped
    path = flight_ends_figure({"a": records, "b": legacy}, tmp_path / "ends.png", layout=make_layout("train"))
    with Image.open(path) as img:
        # two slots (2 and 9) with endings: two panels across, one row per policy
        assert img.size[0] > img.size[1] * 0.8
    one = flight_ends_figure({"a": records}, tmp_path / "one.png", max_panels=1)
    with Image.open(one) as img:
        assert img.size[0] < img.size[1] * 1.6  # only slot 9, where most flights ended
    with pytest.raises(ValueError, match="no failed flight with an end position"):
        flight_ends_figure({"b": legacy}, tmp_path / "none.png")
    with pytest.raises(ValueError, match="max_panels must be at least 1"):
        flight_ends_figure({"a": records}, tmp_path / "none.png", max_panels=0)
