"""UAV kinematics and IMU.

The UAV flies at a constant ``forward_speed`` along x. An action ``(ay, az)`` in [-1, 1]^2 commands
lateral and vertical velocities ``max_speed * action`` (m/s), which the velocity follows with a
first-order lag of time constant ``tau`` (s): ``dv/dt = (v_cmd - v) / tau``. It is integrated exactly
over each substep, so accelerations are real and bounded by ``2 * max_speed / tau``.

IMU, 10 values: velocity (m/s, xyz), acceleration (m/s^2, xyz), and the orientation quaternion
``(w, x, y, z)`` a quadrotor holds to produce that acceleration with zero yaw: its thrust axis points
along ``a + g z``, so it is tilted from vertical by ``acos(t_z)`` about ``z x t``.
"""

from __future__ import annotations

import math

import numpy as np

G = 9.81  # m/s^2
IMU_NOISE_STD = np.array([0.02] * 3 + [0.1] * 3 + [0.005] * 4, dtype=np.float64)
# The IMU reading of the mirror-image flight (y -> -y about the corridor's centre plane): v_y and a_y change sign,
# and so does the quaternion's x (the tilt axis z x t = (-t_y, t_x, 0) turns into (t_y, t_x, 0), the angle stays)
IMU_MIRROR_SIGN = np.array([1, -1, 1, 1, -1, 1, 1, -1, 1, 1], dtype=np.float32)


def velocity_step(v: np.ndarray, v_cmd: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Exact first-order response of velocity ``v`` to ``v_cmd`` over ``dt`` (s)."""
    return v_cmd + (v - v_cmd) * math.exp(-dt / tau)


def position_step(p: np.ndarray, v: np.ndarray, v_cmd: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Exact integral of the first-order velocity response over ``dt`` (s)."""
    decay = 1.0 - math.exp(-dt / tau)
    return p + v_cmd * dt + (v - v_cmd) * tau * decay


def attitude_quaternion(acceleration: np.ndarray) -> np.ndarray:
    """``(w, x, y, z)`` of the zero-yaw attitude whose thrust produces ``acceleration`` (m/s^2)."""
    thrust = np.array([acceleration[0], acceleration[1], acceleration[2] + G])
    t = thrust / np.linalg.norm(thrust)
    axis = np.array([-t[1], t[0], 0.0])  # z x t
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    angle = math.atan2(s, t[2])
    axis /= s
    half = 0.5 * angle
    return np.array([math.cos(half), *(axis * math.sin(half))])


def imu_reading(
    velocity: np.ndarray,
    acceleration: np.ndarray,
    *,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """The 10 IMU values as float32; ``noise`` scales :data:`IMU_NOISE_STD` (needs ``rng``)."""
    out = np.concatenate([velocity, acceleration, attitude_quaternion(acceleration)])
    if noise > 0:
        out = out + rng.normal(0.0, 1.0, size=10) * IMU_NOISE_STD * noise
        out[6:] /= np.linalg.norm(out[6:])
    return out.astype(np.float32)
