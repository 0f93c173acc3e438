import numpy as np
import pytest

from torchrl_vaenav.sim import CorridorSim, ReferencePolicy
from torchrl_vaenav.sim.simulator import NO_OBSTACLE, REWARD_COLLISION, REWARD_STEP, SHELL
from torchrl_vaenav.sim.uav import attitude_quaternion

ZERO = np.zeros(2, dtype=np.float32)


def fly(sim, controller):
    """Step ``controller(sim) -> action`` until the episode ends; returns the last step's results."""
    while True:
        out = sim.step(np.asarray(controller(sim), dtype=np.float32))
        if sim.done:
            return out


def test_observation_shapes_and_ranges(make_sim):
    sim = make_sim(seed=0)
    obs = sim.reset()
    assert obs.pixels.shape == (16, 32, 3) and obs.pixels.dtype == np.uint8
    assert obs.depth.shape == (16, 32) and obs.depth.dtype == np.float32
    assert 0 < obs.depth.min() and obs.depth.max() <= sim.config.far
    assert obs.imu.shape == (10,) and obs.imu.dtype == np.float32
    assert obs.pixels.std() > 10, "the camera sees a textured corridor, not a blank frame"


def test_same_seed_and_actions_are_bit_identical(make_sim):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(30, 2)).astype(np.float32)
    runs = []
    for _ in range(2):
        sim = make_sim(layout="random", imu_noise=1.0)
        frames = [sim.reset(seed=11)]
        for a in actions:
            if sim.done:
                break
            frames.append(sim.step(a)[0])
        runs.append(frames)
    assert len(runs[0]) == len(runs[1])
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a.pixels, b.pixels)
        assert np.array_equal(a.depth, b.depth)
        assert np.array_equal(a.imu, b.imu)


def test_seeds_change_the_start(make_sim):
    sim = make_sim()
    starts = {tuple(np.round(sim.reset(seed=s).imu, 6)) + tuple(sim.position) for s in range(5)}
    assert len(starts) == 5
    sim.reset(seed=1)
    first = sim.position
    sim.reset(seed=1)
    assert np.array_equal(first, sim.position)


def test_straight_into_the_pillar_is_a_frontal_collision(make_sim):
    sim = make_sim(layout=[1], start_jitter=0.0)
    sim.reset()
    _, reward, terminated, truncated, ev = fly(sim, lambda s: ZERO)
    assert ev.collision and terminated and not truncated
    assert ev.collided_obstacle == 1
    assert not ev.side_collision, "the pillar fills the view: not a side collision"
    assert reward == REWARD_COLLISION
    x0 = sim.layout.obstacles[0].x0
    assert x0 - 0.25 <= ev.distance <= x0 - 0.15  # contact at x0 - radius, within one substep


def door_graze(sim):
    """Fly through O3's opening 5 cm from its left side, then drift left near the exit."""
    door = sim.layout.obstacles[0]
    x, y, z = sim.position
    if x < door.x1 - 0.35:
        target = np.array([door.passages[0].y1 - sim.config.uav_radius - 0.05, 2.4])
        return np.clip(2.5 * (target - [y, z]), -1, 1)
    return [1.0, 0.0]


def test_grazing_a_door_frame_after_it_left_the_view_is_a_side_collision(make_sim):
    sim = make_sim(layout=[3], start_jitter=0.0, width=178, height=72)
    sim.reset()
    _, _, _, _, ev = fly(sim, door_graze)
    door = sim.layout.obstacles[0]
    assert ev.collision and ev.collided_obstacle == 3
    assert door.x0 < ev.distance < door.x1, "the contact happens inside the door frame"
    assert ev.side_collision


def test_side_range_is_the_threshold(make_sim):
    """Head-on, the pillar face is ~0.2 m ahead: 'in front' for side_range 1.0 m, not for 0.1 m."""
    for side_range, side in ((1.0, False), (0.1, True)):
        sim = make_sim(layout=[1], start_jitter=0.0, side_range=side_range)
        sim.reset()
        _, _, _, _, ev = fly(sim, lambda s: ZERO)
        assert ev.collided_obstacle == 1 and ev.side_collision is side


def test_ceiling_and_wall_are_shell_collisions(make_sim):
    sim = make_sim(layout=[1], start_jitter=0.0)
    sim.reset()
    _, _, _, _, ev = fly(sim, lambda s: [0.0, 1.0])
    assert ev.collision and ev.collided_obstacle == SHELL and not ev.side_collision
    assert sim.position[2] + sim.config.uav_radius > 5.0 - 0.1
    sim.reset()
    _, _, _, _, ev = fly(sim, lambda s: [-1.0, 0.0])
    assert ev.collided_obstacle == SHELL and sim.position[1] - sim.config.uav_radius < -2.4


def test_passage_counting_and_success(make_sim):
    sim = make_sim(seed=0)
    policy = ReferencePolicy()
    sim.reset(seed=0)
    passed, rewards = [], []
    while not sim.done:
        _, reward, terminated, truncated, ev = sim.step(policy(sim))
        passed.append(ev.obstacles_passed)
        rewards.append(reward)
    assert ev.success and terminated and not truncated
    assert ev.collided_obstacle == NO_OBSTACLE
    assert passed[-1] == 9
    assert np.all(np.diff(passed) >= 0) and set(passed) == set(range(10))
    assert all(r == REWARD_STEP for r in rewards)
    assert ev.distance >= 36.0
    for n, obstacle in enumerate(sim.layout.obstacles, start=1):
        first = passed.index(n)  # the step at which the n-th obstacle was counted
        assert (first + 1) * sim.config.dt * 1.0 > obstacle.x1 + sim.config.uav_radius - 1e-9


def test_step_cap_truncates(make_sim):
    sim = make_sim(max_steps=3)
    sim.reset(seed=0)
    outs = [sim.step(ZERO) for _ in range(3)]
    assert [o[3] for o in outs] == [False, False, True]
    assert not outs[-1][2]


def test_bad_actions(make_sim):
    sim = make_sim(seed=0)
    sim.reset()
    expected = "expected a float array of shape \\(2,\\)"
    for bad, what in [
        ([np.nan, 0.0], "NaN or inf"),
        ([0.0, np.inf], "NaN or inf"),
        (np.zeros(3), "shape \\(3,\\)"),
        (np.zeros((1, 2)), "shape \\(1, 2\\)"),
        (np.array([1, 0]), "dtype int64"),
        (np.array([True, False]), "dtype bool"),
    ]:
        with pytest.raises(ValueError, match=f"{what}.*{expected}"):
            sim.step(np.asarray(bad))
    assert sim.steps == 0, "a rejected action does not advance the simulator"


def test_out_of_range_actions_are_clipped_and_counted(make_sim):
    a, b = make_sim(seed=0), make_sim(seed=0)
    a.reset()
    b.reset()
    obs_a, *_, ev_a = a.step(np.array([3.0, -7.0]))
    obs_b, *_, ev_b = b.step(np.array([1.0, -1.0]))
    assert ev_a.action_clipped and not ev_b.action_clipped
    assert a.clipped_actions == 1 and b.clipped_actions == 0
    assert np.array_equal(obs_a.pixels, obs_b.pixels)


def test_episode_lifecycle_errors(make_sim):
    sim = make_sim(layout=[1], start_jitter=0.0)
    with pytest.raises(RuntimeError, match="before reset"):
        sim.step(ZERO)
    sim.reset()
    fly(sim, lambda s: ZERO)
    with pytest.raises(RuntimeError, match="episode has ended"):
        sim.step(ZERO)
    sim.reset()
    sim.step(ZERO)
    sim.close()
    sim.close()
    with pytest.raises(RuntimeError, match="closed"):
        sim.reset()


def test_many_sims_share_no_state(make_sim):
    a = make_sim(layout=[1], start_jitter=0.0)
    b = make_sim(layout=[2], start_jitter=0.0)
    lone = make_sim(layout=[1], start_jitter=0.0)
    a.reset(), b.reset(), lone.reset()
    for _ in range(5):
        oa = a.step(ZERO)[0]
        b.step(np.array([0.5, 0.5], dtype=np.float32))
        ol = lone.step(ZERO)[0]
        assert np.array_equal(oa.pixels, ol.pixels)
    assert a.client != b.client
    b.close()
    oa = a.step(ZERO)[0]
    assert oa.pixels.shape == (16, 32, 3)


def test_velocity_follows_a_first_order_lag(make_sim):
    sim = make_sim(start_jitter=0.0, control_hz=5.0, tau=0.2)
    sim.reset()
    _, _, _, _, _ = sim.step(np.array([1.0, 0.0], dtype=np.float32))
    vy = sim.velocity[1]
    assert vy == pytest.approx(1.0 - np.exp(-0.2 / 0.2), rel=1e-6)
    imu = sim.step(np.array([1.0, 0.0], dtype=np.float32))[0].imu
    assert imu[0] == pytest.approx(1.0)  # forward speed
    assert imu[4] == pytest.approx((1.0 - sim.velocity[1]) / 0.2, rel=1e-5)  # ay > 0
    quat = imu[6:]
    assert np.linalg.norm(quat) == pytest.approx(1.0, abs=1e-6)
    assert quat[1] < 0, "accelerating to +y tilts the thrust towards +y: a rotation about -x"


def test_attitude_quaternion():
    assert np.allclose(attitude_quaternion(np.zeros(3)), [1, 0, 0, 0])
    q = attitude_quaternion(np.array([0.0, 9.81, 0.0]))  # 45 degrees about -x
    assert np.allclose(q, [np.cos(np.pi / 8), -np.sin(np.pi / 8), 0, 0])


def test_imu_noise(make_sim):
    clean, noisy = make_sim(seed=0, start_jitter=0.0), make_sim(seed=0, start_jitter=0.0, imu_noise=1.0)
    a, b = clean.reset().imu, noisy.reset().imu
    assert not np.array_equal(a, b)
    assert np.abs(a - b).max() < 0.6
    assert np.linalg.norm(b[6:]) == pytest.approx(1.0, abs=1e-6)


def test_random_layout_changes_every_reset(make_sim):
    sim = make_sim(layout="random", seed=0)
    orders = set()
    for _ in range(4):
        sim.reset()
        orders.add(sim.layout.order)
    assert len(orders) > 1
    fixed = make_sim(layout="random", layout_seed=5, seed=0)
    fixed.reset()
    first = fixed.layout
    fixed.reset()
    assert fixed.layout == first


def test_chase_view(make_sim):
    sim = make_sim(seed=0)
    sim.reset()
    image = sim.render_chase()
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    assert (image[..., 0] > 150).sum() > 20, "the UAV marker (red) is in the chase view"


def test_egl_is_opt_in_and_fails_clearly():
    try:
        sim = CorridorSim(width=32, height=16, renderer="egl")
    except RuntimeError as err:
        assert "EGL plugin did not load" in str(err)
    else:
        obs = sim.reset(seed=0)
        assert obs.pixels.shape == (16, 32, 3)
        sim.close()


def test_frames_are_finite_everywhere(make_sim):
    """No renderer artefact (the UAV's own collision body, triangles at the camera plane) leaks in."""
    sim = make_sim()
    for seed in range(60):
        obs = sim.reset(seed=seed)
        assert np.isfinite(obs.depth).all(), seed
    policy = ReferencePolicy()
    sim.reset(seed=0)
    while not sim.done:
        obs = sim.step(policy(sim))[0]
        assert np.isfinite(obs.depth).all()


def test_a_camera_in_the_plane_of_a_spheres_equator_sees_finite_depth():
    """TinyRenderer divides by zero for vertices in the camera's plane (NaN in the z-buffer); such a frame is
    rendered again from 1 mm behind. The pose: a noisy scripted flight of the rearranged corridor, at x = 3.0 m
    beside O7's sphere (equator at x = 3.0 m, first there), 0.3 m from its surface."""
    sim = CorridorSim(layout="rearranged", seed=123)  # the full-size camera: the one that shows the artefact
    try:
        (o7,) = (o for o in sim.layout.obstacles if o.id == 7)
        assert o7.x == 3.0 and o7.spec.sphere is not None
        pose = np.array([3.0, -1.30502214, 2.65531559])
        _, zbuf, _ = sim._camera._render_from(pose, False)
        artefact = ~np.isfinite(zbuf)
        assert artefact.sum() > 100, "the renderer no longer shows the artefact: this test checks nothing"
        depth = sim.render_camera(pose)[1]
        assert np.isfinite(depth).all()
        # where the artefact was, the depth matches a render from 1 cm behind (no vertex in that plane)
        behind = sim.render_camera(pose - [0.01, 0.0, 0.0])[1]
        assert np.median(np.abs(depth - behind)[artefact]) < 0.02
    finally:
        sim.close()


def test_success_passes_every_obstacle_even_a_deep_last_one(make_sim):
    sim = make_sim(layout=[1, 2, 3, 4, 5, 6, 8, 9, 7], start_jitter=0.0)  # O7 (2 m deep) last
    policy = ReferencePolicy()
    sim.reset(seed=0)
    while not sim.done:
        ev = sim.step(policy(sim))[4]
    assert ev.success and ev.obstacles_passed == 9


def test_render_camera_and_views_leave_the_uav_where_it_is(make_sim):
    sim = make_sim()
    sim.reset(seed=0)
    before = sim.position.copy()
    rgb, depth = sim.render_camera((1.0, 0.0, 2.5))  # 2 m before the first obstacle
    assert rgb.shape == (16, 32, 3) and rgb.dtype == np.uint8
    assert depth.shape == (16, 32) and 1.5 < float(depth[8, 16]) < 2.0  # the pillar face, 0.2 m before x = 3
    view = sim.render_view((0.5, -1.5, 4.0), (3.0, 0.0, 2.0), size=(40, 30))
    assert view.shape == (30, 40, 3)
    np.testing.assert_array_equal(sim.position, before)
    with pytest.raises(ValueError, match="3 finite numbers"):
        sim.render_camera((1.0, float("nan"), 2.0))
