"""Simulator configuration: every number the paper leaves open, chosen, documented and checked."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from torchrl_vaenav.sim.geometry import CORRIDOR_LENGTH, MAX_OBSTACLES
from torchrl_vaenav.sim.layouts import DRAWN_LAYOUTS, LayoutSpec, parse_order

RENDERERS = ("tiny", "egl")
FINISHES = ("terminal", "truncate")


@dataclass(frozen=True)
class SimConfig:
    """Configuration of :class:`~torchrl_vaenav.sim.CorridorSim`.

    Args:
        layout: ``"train"``, ``"rearranged"``, ``"random"`` or an explicit order of ids in 1..9.
        layout_seed: for ``"random"``: draw the layout once from this seed (a held-out test
            corridor). ``None`` draws a new random layout at every reset from the simulator's
            generator (randomised training). Ignored for the other layouts.
        width: camera image width (pixels). The paper's camera is 178 x 72.
        height: camera image height (pixels).
        hfov_deg: horizontal field of view (degrees). The vertical one follows from the aspect
            ratio: 44.0 degrees at 178 x 72 and 90 degrees horizontal.
        near: near clipping plane (m).
        far: far clipping plane (m). Depth is clipped at ``far`` and normalised by it.
        control_hz: actions per second. One step lasts ``1 / control_hz`` s.
        substeps: kinematic substeps per control step; collisions are checked at each of them.
        forward_speed: constant speed along x (m/s). The paper's 1 m/s.
        max_speed: lateral and vertical speed (m/s) commanded by an action of +-1.
        tau: time constant (s) of the first-order response of the velocity to its command.
        uav_radius: radius (m) of the UAV's spherical collision body.
        start_jitter: half-range (m) of the uniform start offset in y and z; what makes seeded test
            flights differ.
        imu_noise: scale of the IMU noise; 0 disables it. At 1 the standard deviations are
            0.02 m/s (velocity), 0.1 m/s^2 (acceleration) and 0.005 (quaternion components, the
            quaternion is renormalised).
        side_range: an obstacle collision is a *side collision* when no obstacle pixel of the
            camera frame at the moment of contact is nearer than this (m, depth along the optical
            axis): nothing was close enough in front of the camera (paper section 4.7).
        max_steps: step cap that truncates an episode; ``None`` gives the steps needed to fly the
            corridor plus 10%.
        renderer: ``"tiny"`` (TinyRenderer, CPU, the default) or ``"egl"`` (opt-in, where the EGL
            plugin loads).
        start_spread: share of flights, in [0, 1], that start in the gap just before a random obstacle
            slot 2..n (a uniform draw of y and z across the corridor) instead of at the start line. 0 (the
            paper's single starting point) by default; for training only.
        start_weights: relative weights of the slots a spread start picks, one per slot 2..n (the gap before
            the second obstacle, ..., before the last), non-negative with a positive sum; ``None`` (the default)
            picks them uniformly. ``(1, 2, ..., 8)`` on a 9-obstacle corridor starts 8 times as many spread
            flights before the last obstacle as before the second. Needs ``start_spread > 0``.
        start_obstacle_weights: relative weights of the *obstacles* a spread start is placed before, one per
            obstacle id 1..9 (O1, ..., O9) wherever the layout puts it, non-negative with a positive sum: on a
            random or shuffled corridor the start lands before the obstacle, not before a slot. An obstacle in
            the first slot has the start line before it, so a spread start picked for it starts there; an
            obstacle the layout does not hold is never picked. ``None`` (the default) leaves the slots to
            ``start_weights``; the two exclude each other. Needs ``start_spread > 0``.
        finish: what reaching the end of the corridor does: ``"terminal"`` (the paper: the episode
            terminates) or ``"truncate"`` (the episode is truncated, so a TD target bootstraps from the
            value beyond the finish, and the end wall stands ``far`` + 1 m beyond the finish line, out of
            the camera's range; with ``"terminal"`` it stands 3 m beyond).
        train_share: for a layout drawn at every reset (``"random"`` or ``"shuffled"`` without a
            ``layout_seed``), the share of resets, in [0, 1], that fly the ``"train"`` corridor instead
            of a newly drawn one. 0 (every reset draws) by default; for training only.
        shuffled_share: for ``"random"`` drawn at every reset, the share of resets, in [0, 1], that fly a
            ``"shuffled"`` corridor (the train corridor's obstacles, colours and textures in a new order) instead of
            a new random one; ``train_share + shuffled_share`` is at most 1. 0 by default; for training only.
    """

    layout: LayoutSpec = "train"
    layout_seed: int | None = None
    width: int = 178
    height: int = 72
    hfov_deg: float = 90.0
    near: float = 0.05
    far: float = 10.0
    control_hz: float = 5.0
    substeps: int = 4
    forward_speed: float = 1.0
    max_speed: float = 1.0
    tau: float = 0.2
    uav_radius: float = 0.2
    start_jitter: float = 0.3
    imu_noise: float = 0.0
    side_range: float = 1.0
    max_steps: int | None = None
    renderer: str = "tiny"
    start_spread: float = 0.0
    start_weights: tuple[float, ...] | None = None
    start_obstacle_weights: tuple[float, ...] | None = None
    finish: str = "terminal"
    train_share: float = 0.0
    shuffled_share: float = 0.0
    _order: object = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_order", parse_order(self.layout))
        for name in ("width", "height", "substeps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        positive = ("near", "far", "control_hz", "forward_speed", "max_speed", "tau", "uav_radius")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not 0 < self.hfov_deg < 180:
            raise ValueError(f"hfov_deg must lie in (0, 180) degrees, got {self.hfov_deg!r}")
        if self.far <= self.near:
            raise ValueError(f"far ({self.far}) must exceed near ({self.near})")
        for name in ("start_jitter", "imu_noise", "side_range"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")
        if self.start_jitter > 1.0:
            raise ValueError(f"start_jitter must be at most 1.0 m, got {self.start_jitter!r}")
        if self.max_steps is not None and (
            isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) or self.max_steps <= 0
        ):
            raise ValueError(f"max_steps must be a positive integer or None, got {self.max_steps!r}")
        if not isinstance(self.start_spread, int | float) or not 0 <= self.start_spread <= 1:
            raise ValueError(f"start_spread must be a share in [0, 1], got {self.start_spread!r}")
        self._check_start_weights()
        self._check_start_obstacle_weights()
        if not isinstance(self.train_share, int | float) or not 0 <= self.train_share <= 1:
            raise ValueError(f"train_share must be a share in [0, 1], got {self.train_share!r}")
        if self.train_share > 0 and (self._order not in DRAWN_LAYOUTS or self.layout_seed is not None):
            raise ValueError(
                f"train_share={self.train_share!r} needs a layout drawn at every reset ('random' or 'shuffled' "
                f"with layout_seed None), got layout={self.layout!r}, layout_seed={self.layout_seed!r}"
            )
        if not isinstance(self.shuffled_share, int | float) or not 0 <= self.shuffled_share <= 1:
            raise ValueError(f"shuffled_share must be a share in [0, 1], got {self.shuffled_share!r}")
        if self.shuffled_share > 0 and (self._order != "random" or self.layout_seed is not None):
            raise ValueError(
                f"shuffled_share={self.shuffled_share!r} mixes shuffled corridors into random ones: it needs "
                f"layout='random' with layout_seed None, got layout={self.layout!r}, layout_seed={self.layout_seed!r}"
            )
        if self.train_share + self.shuffled_share > 1:
            raise ValueError(
                f"train_share + shuffled_share must be at most 1 (shares of the resets), got "
                f"{self.train_share!r} + {self.shuffled_share!r}"
            )
        if self.finish not in FINISHES:
            raise ValueError(f"finish must be one of {list(FINISHES)}, got {self.finish!r}")
        if self.renderer not in RENDERERS:
            raise ValueError(f"renderer must be one of {list(RENDERERS)}, got {self.renderer!r}")

    def _check_start_weights(self) -> None:
        weights = self.start_weights
        if weights is None:
            return
        slots = MAX_OBSTACLES - 1 if isinstance(self._order, str) else len(self._order) - 1
        accepted = f"accepted: None, or {slots} non-negative finite weights (slots 2..{slots + 1}) with a positive sum"
        if not isinstance(weights, tuple) or not all(
            isinstance(w, int | float) and not isinstance(w, bool) and math.isfinite(w) and w >= 0 for w in weights
        ):
            raise ValueError(f"start_weights must be a tuple of numbers, got {weights!r}; {accepted}")
        if len(weights) != slots or sum(weights) <= 0:
            raise ValueError(f"start_weights for layout {self.layout!r} got {weights!r}; {accepted}")
        if self.start_spread == 0:
            raise ValueError(f"start_weights={weights!r} weights spread starts, but start_spread is 0")

    def _check_start_obstacle_weights(self) -> None:
        weights = self.start_obstacle_weights
        if weights is None:
            return
        accepted = (
            f"accepted: None, or {MAX_OBSTACLES} non-negative finite weights, one per obstacle O1..O{MAX_OBSTACLES}, "
            "with a positive sum"
        )
        if not isinstance(weights, tuple) or not all(
            isinstance(w, int | float) and not isinstance(w, bool) and math.isfinite(w) and w >= 0 for w in weights
        ):
            raise ValueError(f"start_obstacle_weights must be a tuple of numbers, got {weights!r}; {accepted}")
        if len(weights) != MAX_OBSTACLES or sum(weights) <= 0:
            raise ValueError(f"start_obstacle_weights got {weights!r}; {accepted}")
        if self.start_weights is not None:
            raise ValueError(
                f"start_weights={self.start_weights!r} and start_obstacle_weights={weights!r} both weight the spread "
                "starts: give one (slots or obstacles), not both"
            )
        if self.start_spread == 0:
            raise ValueError(f"start_obstacle_weights={weights!r} weights spread starts, but start_spread is 0")

    @property
    def dt(self) -> float:
        """Duration of one control step (s)."""
        return 1.0 / self.control_hz

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view (degrees), from ``hfov_deg`` and the aspect ratio."""
        half = math.radians(self.hfov_deg) / 2
        return math.degrees(2 * math.atan(math.tan(half) * self.height / self.width))

    @property
    def end_wall_x(self) -> float:
        """Where the corridor's end wall stands (m along x): 3 m beyond the finish line, or out of the
        camera's range (``far`` + 1 m) beyond it when ``finish="truncate"``."""
        return CORRIDOR_LENGTH + (self.far + 1.0 if self.finish == "truncate" else 3.0)

    @property
    def step_cap(self) -> int:
        """Steps after which an episode is truncated."""
        if self.max_steps is not None:
            return self.max_steps
        return math.ceil(1.1 * CORRIDOR_LENGTH / self.forward_speed * self.control_hz)
