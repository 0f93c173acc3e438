"""The simulator's whole-corridor options: spread starts, the finish as a truncation, shuffled layouts."""

import itertools

import numpy as np
import pytest

from torchrl_vaenav.sim import CorridorSim, ReferencePolicy
from torchrl_vaenav.sim.config import SimConfig
from torchrl_vaenav.sim.geometry import CORRIDOR_HEIGHT, CORRIDOR_LENGTH, HALF_WIDTH
from torchrl_vaenav.sim.layouts import TRAIN_ORDER, make_layout
from torchrl_vaenav.sim.obstacles import OBSTACLES


def fly_reference(sim):
    policy = ReferencePolicy()
    while True:
        out = sim.step(policy(sim))
        if sim.done:
            return out


def test_spread_starts_lie_mid_gap_before_a_later_slot(make_sim):
    sim = make_sim(seed=0, start_spread=1.0)
    obstacles = sim.layout.obstacles
    gaps = {0.5 * (a.x1 + b.x0) for a, b in itertools.pairwise(obstacles)}
    starts = []
    for _ in range(60):
        sim.reset()
        x, y, z = sim.position
        starts.append(x)
        assert any(abs(x - g) < 1e-9 for g in gaps), f"x = {x} is not the middle of a gap"
        assert abs(y) < HALF_WIDTH - sim.config.uav_radius and sim.config.uav_radius < z < CORRIDOR_HEIGHT
        assert sim.is_free(sim.position)
    assert len(set(starts)) >= 6, "starts cover most of the slots 2..9"


def test_spread_share_and_the_default_start_line(make_sim):
    sim = make_sim(seed=1, start_spread=0.5)
    at_line = 0
    for _ in range(200):
        sim.reset()
        at_line += sim.position[0] == 0.0
    assert 70 <= at_line <= 130, f"{at_line} of 200 flights at the start line with start_spread=0.5"
    # start_spread=0 draws nothing more than before: the same starts as a simulator built without the option
    a, b = make_sim(seed=3), make_sim(seed=3, start_spread=0.0)
    for _ in range(5):
        a.reset(), b.reset()
        assert a.position[0] == 0.0 and np.array_equal(a.position, b.position)


def test_start_weights_pick_the_slots(make_sim):
    """Weighted spread starts land only in weighted slots, in proportion; None keeps the uniform draw's sequence."""
    weights = (0, 0, 0, 0, 0, 0, 1, 3)  # the gaps before O8 and O9 only
    sim = make_sim(seed=2, start_spread=1.0, start_weights=weights)
    obstacles = sim.layout.obstacles
    gap = {round(0.5 * (a.x1 + b.x0), 6): slot for slot, (a, b) in enumerate(itertools.pairwise(obstacles), 1)}
    counts = {7: 0, 8: 0}
    for _ in range(200):
        sim.reset()
        counts[gap[round(sim.position[0], 6)]] += 1
    assert 120 <= counts[8] <= 180, f"{counts}: about 3 of 4 starts before the last obstacle"
    a, b = make_sim(seed=4, start_spread=1.0), make_sim(seed=4, start_spread=1.0, start_weights=None)
    for _ in range(5):
        a.reset(), b.reset()
        assert np.array_equal(a.position, b.position)


@pytest.mark.parametrize(
    ("layout", "weights", "match"),
    [
        ("train", (1,) * 7, "start_weights for layout 'train' got .*; accepted: None, or 8 non-negative"),
        ("3-5-9", (1, 1, 1), "accepted: None, or 2 non-negative finite weights \\(slots 2..3\\)"),
        ("train", (1,) * 7 + (-1,), "start_weights must be a tuple of numbers"),
        ("train", (0,) * 8, "with a positive sum"),
        ("train", [1] * 8, "must be a tuple of numbers, got \\[1,"),
    ],
)
def test_bad_start_weights(layout, weights, match):
    with pytest.raises(ValueError, match=match):
        SimConfig(layout=layout, start_spread=0.5, start_weights=weights)


def test_start_weights_need_spread_starts():
    with pytest.raises(ValueError, match="weights spread starts, but start_spread is 0"):
        SimConfig(start_weights=(1,) * 8)


def test_start_obstacle_weights_follow_the_obstacle_on_random_corridors(make_sim):
    """Starts weighted on O9 land in the gap before O9 wherever the drawn corridor puts it, and at the start line
    when O9 stands first; a layout without O9 starts every flight at the start line."""
    weights = (0,) * 8 + (1,)
    sim = make_sim(seed=5, layout="random", start_spread=1.0, start_obstacle_weights=weights)
    before_o9, at_line, slots = 0, 0, set()
    for _ in range(60):
        sim.reset()
        obstacles = sim.layout.obstacles
        slot = next(i for i, o in enumerate(obstacles) if o.id == 9)
        x = sim.position[0]
        if slot == 0:
            assert x == 0.0, f"O9 first: the start line, got x = {x}"
            at_line += 1
        else:
            assert abs(x - 0.5 * (obstacles[slot - 1].x1 + obstacles[slot].x0)) < 1e-9, f"not before O9 (slot {slot})"
            before_o9 += 1
            slots.add(slot)
    assert before_o9 + at_line == 60 and len(slots) >= 4, f"O9 in {sorted(slots)}: the start follows it, not a slot"
    no_o9 = make_sim(seed=6, layout="3-5-7", start_spread=1.0, start_obstacle_weights=weights)
    for _ in range(5):
        no_o9.reset()
        assert no_o9.position[0] == 0.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"start_obstacle_weights": (1,) * 8}, "start_obstacle_weights got .*; accepted: None, or 9 non-negative"),
        ({"start_obstacle_weights": (0,) * 9}, "with a positive sum"),
        ({"start_obstacle_weights": [1] * 9}, "must be a tuple of numbers, got \\[1,"),
        ({"start_obstacle_weights": (1,) * 9, "start_weights": (1,) * 8}, "both weight the spread starts"),
        ({"start_obstacle_weights": (1,) * 9, "start_spread": 0.0}, "weights spread starts, but start_spread is 0"),
    ],
)
def test_bad_start_obstacle_weights(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SimConfig(**{"start_spread": 0.5, **kwargs})


def test_finish_truncates_and_moves_the_end_wall():
    terminal, truncate = CorridorSim(seed=0), CorridorSim(seed=0, finish="truncate")
    try:
        for sim in (terminal, truncate):
            sim.reset()
        _, reward, term, trunc, events = fly_reference(terminal)
        assert events.success and term and not trunc
        _, reward, term, trunc, events = fly_reference(truncate)
        assert events.success and trunc and not term and reward > 0
        assert terminal.config.end_wall_x == CORRIDOR_LENGTH + 3.0
        assert truncate.config.end_wall_x > CORRIDOR_LENGTH + truncate.config.far
        # from the finish line the end wall is 3 m ahead in the terminal corridor, out of range in the other
        at_finish = (CORRIDOR_LENGTH, 0.0, 2.5)
        centre = slice(30, 42), slice(80, 98)
        assert terminal.render_camera(at_finish)[1][centre].max() < 3.1
        assert truncate.render_camera(at_finish)[1][centre].min() >= truncate.config.far - 1e-3
    finally:
        terminal.close()
        truncate.close()


def test_shuffled_layout_changes_order_only(make_sim):
    sim = make_sim(seed=0, layout="shuffled")
    orders = set()
    for _ in range(5):
        sim.reset()
        layout = sim.layout
        orders.add(layout.order)
        assert sorted(layout.order) == list(TRAIN_ORDER)
        assert layout.texture_style == 0
        for o in layout.obstacles:
            assert o.dy == 0.0 and o.colour == OBSTACLES[o.id].colour
    assert len(orders) > 1, "a new order at each reset"
    fixed = make_sim(seed=5, layout="shuffled", layout_seed=7)
    first = fixed.layout.order
    fixed.reset()
    assert fixed.layout.order == first == make_layout("shuffled", np.random.default_rng(7)).order


@pytest.mark.parametrize("layout", ["shuffled", "random"])
def test_train_share_mixes_the_train_corridor_into_drawn_layouts(make_sim, layout):
    sim = make_sim(seed=2, layout=layout, train_share=0.5)
    trains = 0
    for _ in range(100):
        sim.reset()
        if sim.layout.name == "train":
            trains += 1
            assert sim.layout.order == TRAIN_ORDER and sim.layout.texture_style == 0
            assert all(o.dy == 0.0 and o.colour == OBSTACLES[o.id].colour for o in sim.layout.obstacles)
        else:
            assert sim.layout.name == layout
    assert 30 <= trains <= 70, f"{trains} of 100 resets flew the train corridor with train_share=0.5"
    # train_share=0 draws nothing more than before: the same corridors as a simulator built without the option
    a, b = make_sim(seed=3, layout=layout), make_sim(seed=3, layout=layout, train_share=0.0)
    for _ in range(5):
        a.reset(), b.reset()
        assert a.layout == b.layout and np.array_equal(a.position, b.position)


def test_shuffled_share_mixes_shuffled_corridors_into_random_ones(make_sim):
    sim = make_sim(seed=4, layout="random", train_share=0.3, shuffled_share=0.3)
    names = []
    for _ in range(150):
        sim.reset()
        names.append(sim.layout.name)
        if sim.layout.name == "shuffled":  # the train corridor's obstacles, colours and textures, a new order
            assert sorted(sim.layout.order) == sorted(TRAIN_ORDER) and sim.layout.texture_style == 0
            assert all(o.dy == 0.0 and o.colour == OBSTACLES[o.id].colour for o in sim.layout.obstacles)
    counts = {name: names.count(name) for name in ("train", "shuffled", "random")}
    assert sum(counts.values()) == 150
    for name, count in counts.items():
        assert 25 <= count <= 75, f"{count} of 150 resets flew a {name} corridor with shares 0.3 / 0.3 / 0.4"
    # shuffled_share=0 draws what train_share alone drew
    a = make_sim(seed=3, layout="random", train_share=0.5)
    b = make_sim(seed=3, layout="random", train_share=0.5, shuffled_share=0.0)
    for _ in range(5):
        a.reset(), b.reset()
        assert a.layout == b.layout and np.array_equal(a.position, b.position)


def test_is_free(make_sim):
    sim = make_sim(seed=0)
    sim.reset()
    before = sim.position
    o1 = sim.layout.obstacles[0]
    wall = next(b for b in o1.boxes if b.rect.y1 - b.rect.y0 > 0.5)
    assert not sim.is_free(wall.centre)
    assert sim.is_free((1.0, 0.0, 2.5))
    assert not sim.is_free((1.0, HALF_WIDTH - 0.05, 2.5)), "touching the side wall"
    assert np.array_equal(sim.position, before), "the UAV did not move"


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("start_spread", 1.5, "start_spread must be a share in \\[0, 1\\]"),
        ("start_spread", -0.1, "start_spread must be a share"),
        ("finish", "bonus", "finish must be one of \\['terminal', 'truncate'\\]"),
        ("train_share", 1.5, "train_share must be a share in \\[0, 1\\]"),
        ("train_share", 0.5, "train_share=0.5 needs a layout drawn at every reset .* got layout='train'"),
        ("shuffled_share", 1.5, "shuffled_share must be a share in \\[0, 1\\]"),
        (
            "shuffled_share",
            0.5,
            "shuffled_share=0.5 mixes shuffled corridors into random ones: it needs",
        ),
    ],
)
def test_bad_lever_values(field, value, match):
    with pytest.raises(ValueError, match=match):
        SimConfig(**{field: value})


def test_train_share_needs_a_layout_drawn_at_every_reset():
    with pytest.raises(ValueError, match="got layout='random', layout_seed=1001"):
        SimConfig(layout="random", layout_seed=1001, train_share=0.5)


def test_shuffled_share_needs_random_drawn_at_every_reset_and_shares_summing_to_at_most_one():
    with pytest.raises(ValueError, match="got layout='shuffled', layout_seed=None"):
        SimConfig(layout="shuffled", shuffled_share=0.5)
    with pytest.raises(ValueError, match="got layout='random', layout_seed=1001"):
        SimConfig(layout="random", layout_seed=1001, shuffled_share=0.5)
    with pytest.raises(ValueError, match=r"train_share \+ shuffled_share must be at most 1 .* got 0.6 \+ 0.5"):
        SimConfig(layout="random", train_share=0.6, shuffled_share=0.5)


def test_shuffled_needs_a_generator():
    with pytest.raises(ValueError, match="'shuffled' layout needs a numpy Generator"):
        make_layout("shuffled")
