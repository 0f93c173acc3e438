"""``CorridorSim``: the corridor world, one pybullet DIRECT client and one random generator each."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

import numpy as np
import pybullet as p

from torchrl_vaenav.sim.camera import Camera, render_chase, render_view
from torchrl_vaenav.sim.config import SimConfig
from torchrl_vaenav.sim.geometry import CORRIDOR_HEIGHT, CORRIDOR_LENGTH, HALF_WIDTH
from torchrl_vaenav.sim.layouts import DRAWN_LAYOUTS, Layout, make_layout
from torchrl_vaenav.sim.uav import imu_reading, position_step, velocity_step
from torchrl_vaenav.sim.world import PARKED, World, build_world, set_layout

REWARD_STEP = 0.2  # per step without collision (paper Table 3)
REWARD_COLLISION = -2.0  # on collision (paper Table 3)
NO_OBSTACLE = -1  # ``collided_obstacle`` when nothing was hit
SHELL = 0  # ``collided_obstacle`` for the floor, ceiling or a side wall


@dataclass(frozen=True)
class Observation:
    """What the UAV senses: ``pixels`` [H, W, 3] uint8, ``depth`` [H, W] float32 (m), ``imu`` [10] float32."""

    pixels: np.ndarray
    depth: np.ndarray
    imu: np.ndarray


@dataclass(frozen=True)
class Events:
    """What happened by the end of a step.

    Attributes:
        distance: distance flown along x since the start line (m).
        obstacles_passed: obstacles whose far face the whole UAV has passed.
        collision: any contact with an obstacle, a wall, the floor or the ceiling.
        side_collision: an obstacle contact while no obstacle pixel was nearer than ``side_range``.
        collided_obstacle: id (1..9) of the obstacle hit, ``0`` for the shell, ``-1`` for none.
        success: the UAV reached the end of the corridor.
        action_clipped: the action had finite components outside [-1, 1] and was clipped.
    """

    distance: float = 0.0
    obstacles_passed: int = 0
    collision: bool = False
    side_collision: bool = False
    collided_obstacle: int = NO_OBSTACLE
    success: bool = False
    action_clipped: bool = False


class CorridorSim:
    """The corridor of the paper's section 4.2 in pybullet, with a kinematic UAV and a camera.

    Args:
        config: a :class:`SimConfig`; keyword ``overrides`` replace its fields.
        seed: seed of the simulator's generator (start jitter, random layouts, IMU noise).

    Examples:
        >>> sim = CorridorSim(width=32, height=16, seed=0)
        >>> obs = sim.reset()
        >>> obs, reward, terminated, truncated, events = sim.step([0.0, 0.0])
        >>> obs.pixels.shape, reward
        ((16, 32, 3), 0.2)
        >>> sim.close()
    """

    def __init__(self, config: SimConfig | None = None, *, seed: int | None = None, **overrides) -> None:
        config = config or SimConfig()
        if overrides:
            config = dataclasses.replace(config, **overrides)
        self.config = config
        self._rng = np.random.default_rng(seed)
        self._client = p.connect(p.DIRECT)
        self._egl_plugin = None
        if config.renderer == "egl":
            self._load_egl()
        self._fixed_layout = self._fixed_layout_or_none()
        layout = self._fixed_layout or make_layout(config.layout, self._rng)
        self._world: World = build_world(
            self._client,
            layout,
            uav_radius=config.uav_radius,
            meshes=config.renderer == "tiny",
            end_x=config.end_wall_x,
        )
        self._camera = Camera(self._client, config)
        self.clipped_actions = 0
        self._position = np.zeros(3)
        self._velocity = np.zeros(3)
        self._acceleration = np.zeros(3)
        self._steps = 0
        self._done = True
        self._started = False
        self._events = Events()

    # ----------------------------------------------------------------------------------- set-up
    def _load_egl(self) -> None:
        import pkgutil

        loader = pkgutil.get_loader("eglRenderer")
        plugin = -1
        if loader is not None:
            plugin = p.loadPlugin(loader.get_filename(), "_eglRendererPlugin", physicsClientId=self._client)
        if plugin < 0:
            p.disconnect(self._client)
            raise RuntimeError("renderer='egl' was requested but the EGL plugin did not load; use renderer='tiny'")
        self._egl_plugin = plugin

    def _fixed_layout_or_none(self) -> Layout | None:
        cfg = self.config
        if cfg.layout not in DRAWN_LAYOUTS:
            return make_layout(cfg.layout)
        if cfg.layout_seed is not None:
            return make_layout(cfg.layout, np.random.default_rng(cfg.layout_seed))
        return None

    # ----------------------------------------------------------------------------------- state
    @property
    def client(self) -> int:
        return self._client

    @property
    def layout(self) -> Layout:
        return self._world.layout

    @property
    def position(self) -> np.ndarray:
        """UAV centre (m)."""
        return self._position.copy()

    @property
    def velocity(self) -> np.ndarray:
        """UAV velocity (m/s)."""
        return self._velocity.copy()

    @property
    def steps(self) -> int:
        return self._steps

    @property
    def done(self) -> bool:
        return self._done

    @property
    def events(self) -> Events:
        return self._events

    def set_layout_mix(self, train_share: float, shuffled_share: float) -> None:
        """Fly the train corridor at a share ``train_share`` of the later resets and a shuffled one at
        ``shuffled_share`` (a layout drawn at every reset: :class:`SimConfig`'s fields of those names, checked as
        they are); the current flight keeps its corridor. A training curriculum's stages call it."""
        self.config = dataclasses.replace(self.config, train_share=train_share, shuffled_share=shuffled_share)

    def seed(self, seed: int | None) -> None:
        """Reseed the simulator's only generator."""
        self._rng = np.random.default_rng(seed)

    def rng_state(self) -> str:
        """The generator's state as JSON text (what a checkpoint stores; see :meth:`set_rng_state`)."""
        return json.dumps(self._rng.bit_generator.state)

    def set_rng_state(self, state: str) -> None:
        """Restore a state from :meth:`rng_state`: later resets draw what they would have drawn.

        Raises:
            ValueError: ``state`` is not the JSON of this simulator's bit generator's state.
        """
        try:
            self._rng.bit_generator.state = json.loads(state)
        except (TypeError, ValueError, KeyError) as err:
            raise ValueError(f"not a simulator RNG state (from CorridorSim.rng_state()): {err}") from None

    # ----------------------------------------------------------------------------------- episode
    def reset(self, *, seed: int | None = None) -> Observation:
        """Start a flight at the start line with a seeded jitter of the start point (or, for a share
        ``start_spread`` of flights, in the gap before a random obstacle slot, drawn uniformly, by
        ``start_weights`` or by ``start_obstacle_weights``)."""
        self._check_open()
        if seed is not None:
            self.seed(seed)
        if self._fixed_layout is None:
            set_layout(self._world, self._draw_layout())
        self._position = self._start_position()
        self._velocity = np.array([self.config.forward_speed, 0.0, 0.0])
        self._acceleration = np.zeros(3)
        self._steps = 0
        self._done = False
        self._started = True
        self._events = Events()
        rgb, depth, _ = self._camera.render(self._position)
        return Observation(rgb, depth, self._imu())

    def _draw_layout(self) -> Layout:
        """A reset's corridor for a drawn layout: a new draw, or for a share ``train_share`` of resets the train
        corridor, and for a share ``shuffled_share`` a shuffled one."""
        cfg = self.config
        # the draw is made only when mixing, so shares of 0 keep the generator's sequence as it was
        if cfg.train_share > 0 or cfg.shuffled_share > 0:
            u = self._rng.uniform()
            if u < cfg.train_share:
                return make_layout("train")
            if u < cfg.train_share + cfg.shuffled_share:
                return make_layout("shuffled", self._rng)
        return make_layout(cfg.layout, self._rng)

    def _start_position(self) -> np.ndarray:
        cfg, rng = self.config, self._rng
        obstacles = self.layout.obstacles
        # the draw is made only when spreading, so start_spread=0 keeps the generator's sequence as it was
        if cfg.start_spread > 0 and len(obstacles) > 1 and rng.uniform() < cfg.start_spread:
            weights = cfg.start_weights
            if cfg.start_obstacle_weights is not None:  # one weight per obstacle id, wherever the layout puts it
                p = np.asarray([cfg.start_obstacle_weights[o.id - 1] for o in obstacles], dtype=float)
                if p.sum() > 0:
                    slot = int(rng.choice(len(p), p=p / p.sum()))
                    if slot == 0:  # the start line stands before the first slot's obstacle
                        return self._start_line_position()
                else:  # no obstacle of this layout is weighted: its spread start is the start line
                    return self._start_line_position()
            elif weights is None:
                slot = int(rng.integers(1, len(obstacles)))
            else:  # one weight per slot 2..n (validated by SimConfig against the layout's length)
                p = np.asarray(weights, dtype=float)
                slot = 1 + int(rng.choice(len(p), p=p / p.sum()))
            x = 0.5 * (obstacles[slot - 1].x1 + obstacles[slot].x0)  # mid-gap: no obstacle there
            margin = cfg.uav_radius + 0.3
            y = rng.uniform(-HALF_WIDTH + margin, HALF_WIDTH - margin)
            z = rng.uniform(margin, CORRIDOR_HEIGHT - margin)
            return np.array([x, y, z])
        return self._start_line_position()

    def _start_line_position(self) -> np.ndarray:
        j = self.config.start_jitter
        dy, dz = self._rng.uniform(-j, j, size=2) if j > 0 else (0.0, 0.0)
        return np.array([0.0, dy, 0.5 * CORRIDOR_HEIGHT + dz])

    def step(self, action) -> tuple[Observation, float, bool, bool, Events]:
        """Apply ``action = (vy, vz)`` in [-1, 1]^2 for one control period.

        Returns:
            ``(observation, reward, terminated, truncated, events)``.

        Raises:
            ValueError: an action of the wrong shape or dtype, or with NaN or inf.
            RuntimeError: stepping before ``reset`` or after the episode ended.
        """
        self._check_open()
        if not self._started:
            raise RuntimeError("step() before reset(): call reset() to start an episode")
        if self._done:
            raise RuntimeError("the episode has ended (collision, success or step cap); call reset() first")
        command, clipped = self._check_action(action)
        cfg = self.config
        v_cmd = np.array([cfg.forward_speed, *(command * cfg.max_speed)])
        dt = cfg.dt / cfg.substeps
        hit = NO_OBSTACLE
        for _ in range(cfg.substeps):
            self._position = position_step(self._position, self._velocity, v_cmd, dt, cfg.tau)
            self._velocity = velocity_step(self._velocity, v_cmd, dt, cfg.tau)
            hit = self._contact()
            if hit != NO_OBSTACLE:
                break
        p.resetBasePositionAndOrientation(self._world.uav, PARKED, (0, 0, 0, 1), physicsClientId=self._client)
        self._acceleration = (v_cmd - self._velocity) / cfg.tau
        self._acceleration[0] = 0.0
        self._steps += 1
        collision = hit != NO_OBSTACLE
        rgb, depth, seg = self._camera.render(self._position, segmentation=hit > SHELL)
        side = hit > SHELL and not self._obstacle_in_front(depth, seg)
        x = float(self._position[0])
        success = not collision and x >= CORRIDOR_LENGTH
        self._events = Events(
            distance=x,
            # reaching the finish line passes every obstacle, even O7 (2 m deep) in the last slot, whose far
            # face plus the radius lies 0.2 m beyond the line
            obstacles_passed=len(self.layout.obstacles)
            if success
            else sum(o.x1 + cfg.uav_radius < x for o in self.layout.obstacles),
            collision=collision,
            side_collision=side,
            collided_obstacle=self.layout.obstacles[hit - 1].id if hit > SHELL else hit,
            success=success,
            action_clipped=clipped,
        )
        # finish="truncate": the flight ends at the finish line, but a TD target bootstraps beyond it
        terminated = collision or (success and cfg.finish == "terminal")
        truncated = not terminated and (success or self._steps >= cfg.step_cap)
        self._done = terminated or truncated
        reward = REWARD_COLLISION if collision else REWARD_STEP
        return Observation(rgb, depth, self._imu()), reward, terminated, truncated, self._events

    def _check_action(self, action) -> tuple[np.ndarray, bool]:
        expected = "expected a float array of shape (2,) = (vy, vz) in [-1, 1]"
        a = np.asarray(action)
        if a.dtype.kind != "f":
            raise ValueError(f"action has dtype {a.dtype}; {expected}")
        if a.shape != (2,):
            raise ValueError(f"action has shape {a.shape}; {expected}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action {a.tolist()} holds NaN or inf; {expected}")
        clipped = bool(np.any(np.abs(a) > 1.0))
        if clipped:
            self.clipped_actions += 1
        return np.clip(a.astype(np.float64), -1.0, 1.0), clipped

    def _contact(self) -> int:
        """Slot + 1 of the obstacle touched, ``SHELL`` for walls/floor/ceiling, else ``NO_OBSTACLE``."""
        x, y, z = self._position
        r = self.config.uav_radius
        moved = False
        for obstacle, bodies in zip(self.layout.obstacles, self._world.obstacle_bodies, strict=True):
            if obstacle.x0 - r <= x <= obstacle.x1 + r:
                if not moved:
                    p.resetBasePositionAndOrientation(
                        self._world.uav, self._position.tolist(), (0, 0, 0, 1), physicsClientId=self._client
                    )
                    moved = True
                for body in bodies:
                    if p.getClosestPoints(self._world.uav, body, 0.0, physicsClientId=self._client):
                        return obstacle.slot + 1
        if abs(y) + r > HALF_WIDTH or z - r < 0.0 or z + r > CORRIDOR_HEIGHT:
            return SHELL
        return NO_OBSTACLE

    def is_free(self, position) -> bool:
        """Whether the UAV's sphere at ``position`` (x, y, z in m) touches nothing (no obstacle, wall, floor or
        ceiling); the UAV itself does not move."""
        self._check_open()
        saved = self._position
        self._position = np.asarray(position, dtype=float)
        try:
            hit = self._contact()
        finally:
            self._position = saved
            p.resetBasePositionAndOrientation(self._world.uav, PARKED, (0, 0, 0, 1), physicsClientId=self._client)
        return hit == NO_OBSTACLE

    def _obstacle_in_front(self, depth: np.ndarray, seg: np.ndarray) -> bool:
        """Any obstacle pixel nearer than ``side_range`` in the frame taken at the contact."""
        bodies = np.fromiter(self._world.body_to_slot, dtype=np.int32)
        near = depth <= self.config.side_range
        return bool(np.any(np.isin(seg[near], bodies)))

    def _imu(self) -> np.ndarray:
        return imu_reading(self._velocity, self._acceleration, noise=self.config.imu_noise, rng=self._rng)

    # ----------------------------------------------------------------------------------- views
    def render_chase(self) -> np.ndarray:
        """A chase view from behind the UAV, which is drawn as a red sphere: ``[240, 320, 3]`` uint8."""
        self._check_open()
        marker, cid = self._world.marker, self._client
        p.resetBasePositionAndOrientation(marker, self._position.tolist(), (0, 0, 0, 1), physicsClientId=cid)
        image = render_chase(cid, self._position, self._camera.renderer)
        p.resetBasePositionAndOrientation(marker, PARKED, (0, 0, 0, 1), physicsClientId=cid)
        return image

    def render_camera(self, position) -> tuple[np.ndarray, np.ndarray]:
        """The UAV camera's ``(rgb [H, W, 3] uint8, depth [H, W] m)`` from ``position``, without moving the UAV."""
        self._check_open()
        position = np.asarray(position, dtype=float)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            raise ValueError(f"position must be 3 finite numbers (x, y, z in m), got {position.tolist()}")
        rgb, depth, _ = self._camera.render(position)
        return rgb, depth

    def render_view(self, eye, target, *, size=(320, 240), fov: float = 60.0) -> np.ndarray:
        """Any view of the corridor, from ``eye`` towards ``target`` (m): ``[h, w, 3]`` uint8."""
        self._check_open()
        return render_view(self._client, eye, target, size=size, fov=fov, renderer=self._camera.renderer)

    # ----------------------------------------------------------------------------------- life
    def _check_open(self) -> None:
        if self._client is None:
            raise RuntimeError("this CorridorSim is closed")

    def close(self) -> None:
        """Disconnect from pybullet; closing twice is harmless."""
        if self._client is not None:
            if self._egl_plugin is not None:
                p.unloadPlugin(self._egl_plugin, physicsClientId=self._client)
            p.disconnect(self._client)
            self._client = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
