import pytest

from torchrl_vaenav.sim import SimConfig


def test_vertical_fov_from_aspect():
    assert SimConfig().vfov_deg == pytest.approx(44.0, abs=0.05)


def test_step_cap_covers_the_corridor():
    cfg = SimConfig(control_hz=5.0)
    assert cfg.step_cap >= 36 * 5
    assert SimConfig(max_steps=7).step_cap == 7


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("width", 0, "width must be a positive integer"),
        ("height", -3, "height must be a positive integer"),
        ("width", 2.5, "width must be a positive integer"),
        ("substeps", 0, "substeps must be a positive integer"),
        ("control_hz", 0.0, "control_hz must be a positive finite number"),
        ("uav_radius", -0.1, "uav_radius must be a positive finite number"),
        ("far", float("inf"), "far must be a positive finite number"),
        ("hfov_deg", 180.0, "hfov_deg must lie in"),
        ("imu_noise", -1.0, "imu_noise must be a non-negative"),
        ("max_steps", 0, "max_steps must be a positive integer or None"),
        ("renderer", "opengl", "renderer must be one of \\['tiny', 'egl'\\]"),
    ],
)
def test_bad_values(field, value, match):
    with pytest.raises(ValueError, match=match):
        SimConfig(**{field: value})


def test_far_beyond_near():
    with pytest.raises(ValueError, match="far .* must exceed near"):
        SimConfig(near=1.0, far=0.5)
