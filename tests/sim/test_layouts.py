import numpy as np
import pytest

from torchrl_vaenav.sim import OBSTACLES, REARRANGED_ORDER, SimConfig, make_layout, parse_order
from torchrl_vaenav.sim.geometry import CORRIDOR_HEIGHT, HALF_WIDTH
from torchrl_vaenav.sim.layouts import MAX_OFFSET


def test_named_orders():
    assert make_layout("train").order == tuple(range(1, 10))
    assert make_layout("rearranged").order == REARRANGED_ORDER == (7, 5, 8, 9, 2, 1, 6, 4, 3)


@pytest.mark.parametrize("spec", [[3], (9, 1), "7-5-8", [np.int64(4)]])
def test_explicit_orders(spec):
    order = make_layout(spec).order
    assert order == tuple(int(i) for i in (spec.split("-") if isinstance(spec, str) else spec))


def test_obstacles_every_4_m():
    xs = [o.x for o in make_layout("train").obstacles]
    assert np.allclose(np.diff(xs), 4.0)


def test_random_layout_is_seeded():
    a = make_layout("random", np.random.default_rng(3))
    b = make_layout("random", np.random.default_rng(3))
    c = make_layout("random", np.random.default_rng(4))
    assert a == b
    assert a != c
    assert sorted(a.order) == list(range(1, 10))
    assert all(abs(o.dy) <= MAX_OFFSET for o in a.obstacles)


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("corridor", "unknown layout 'corridor'.*accepted: one of \\['train', 'rearranged', 'random', 'shuffled'\\]"),
        ([0, 1], "ids outside 1..9: \\[0\\]"),
        ([1, 10], "ids outside 1..9: \\[10\\]"),
        ([1, 2, 1], "repeats ids \\[1\\]"),
        ([], "layout is empty"),
        ([1.5], "non-integer"),
        ([True], "non-integer"),
        (3, "not a name or a sequence"),
    ],
)
def test_bad_layouts(spec, match):
    with pytest.raises(ValueError, match=match):
        parse_order(spec)
    with pytest.raises(ValueError, match=match):
        SimConfig(layout=spec)


def test_random_needs_a_generator():
    with pytest.raises(ValueError, match="needs a numpy Generator"):
        make_layout("random")


def test_every_obstacle_passable_with_margin():
    radius = SimConfig().uav_radius
    layouts = [make_layout("train")] + [make_layout("random", np.random.default_rng(s)) for s in range(200)]
    for layout in layouts:
        for o in layout.obstacles:
            assert o.margin(radius) >= 0.3, (o.spec.name, o.dy)
            for pa in o.passages:
                assert -HALF_WIDTH <= pa.y0 < pa.y1 <= HALF_WIDTH
                assert 0 <= pa.z0 < pa.z1 <= CORRIDOR_HEIGHT


def test_library_shapes():
    assert sorted(OBSTACLES) == list(range(1, 10))
    assert len({(s.parts, s.sphere) for s in OBSTACLES.values()}) == 9, "shapes must be distinct"
    assert OBSTACLES[7].specular and OBSTACLES[7].sphere is not None
    for door in (3, 9):
        assert len(OBSTACLES[door].parts) == 4 and len(OBSTACLES[door].passages) == 1
