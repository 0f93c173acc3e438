"""The forward monocular camera and the chase view.

The camera sits at the UAV's centre (the UAV has no visual shape, so it never sees itself) and looks
along +x with z up. RGB comes straight from the renderer; metric depth is linearised from the
z-buffer, ``z = far * near / (far - (far - near) * d)``, i.e. distance along the optical axis (m),
clipped to ``far``.

TinyRenderer writes NaN into the z-buffer where a mesh has vertices in the camera's own plane (the camera at
x = 3.0 m beside a sphere whose equator lies at x = 3.0 m: the perspective divide by a zero depth). Such a frame
is rendered again from :data:`NUDGE_M` behind (then twice that), which no flight can tell apart; depth that stays
non-finite after that is set to ``near``.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from torchrl_vaenav.sim.config import SimConfig
from torchrl_vaenav.sim.world import SHELL_X0

LIGHT = {
    "lightDirection": (-0.4, 0.3, 1.0),
    "lightColor": (1.0, 1.0, 1.0),
    "lightDistance": 10.0,
    "shadow": 0,
    "lightAmbientCoeff": 0.55,
    "lightDiffuseCoeff": 0.5,
    "lightSpecularCoeff": 0.9,
}
CHASE_SIZE = (320, 240)  # pixels
NUDGE_M = 1e-3  # how far behind a frame with a non-finite z-buffer is rendered again (m)


class Camera:
    """Renders the onboard view of one simulator.

    Args:
        client: pybullet client id.
        config: the simulator's configuration (size, field of view, planes, renderer).
    """

    def __init__(self, client: int, config: SimConfig) -> None:
        self.client = client
        self.width, self.height = config.width, config.height
        self.near, self.far = config.near, config.far
        self.projection = p.computeProjectionMatrixFOV(
            fov=config.vfov_deg, aspect=config.width / config.height, nearVal=config.near, farVal=config.far
        )
        self.renderer = p.ER_TINY_RENDERER if config.renderer == "tiny" else p.ER_BULLET_HARDWARE_OPENGL

    def render(self, position, *, segmentation: bool = False):
        """Render from ``position`` (m).

        Returns:
            ``(rgb [H, W, 3] uint8, depth [H, W] float32 in m, seg [H, W] int32 or None)``.
        """
        x, y, z = position
        for back in (0.0, NUDGE_M, 2 * NUDGE_M):
            rgba, zbuf, seg = self._render_from((x - back, y, z), segmentation)
            if np.isfinite(zbuf).all():
                break
        depth = self.far * self.near / (self.far - (self.far - self.near) * zbuf)
        np.minimum(depth, self.far, out=depth)
        np.nan_to_num(depth, copy=False, nan=self.near)
        return rgba[..., :3].copy(), depth, seg

    def _render_from(self, eye, segmentation: bool):
        x, y, z = eye
        view = p.computeViewMatrix((x, y, z), (x + 1.0, y, z), (0, 0, 1), physicsClientId=self.client)
        flags = 0 if segmentation else p.ER_NO_SEGMENTATION_MASK
        _, _, rgba, zbuf, seg = p.getCameraImage(
            self.width,
            self.height,
            viewMatrix=view,
            projectionMatrix=self.projection,
            renderer=self.renderer,
            flags=flags,
            physicsClientId=self.client,
            **LIGHT,
        )
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)
        zbuf = np.asarray(zbuf, dtype=np.float32).reshape(self.height, self.width)
        seg_out = np.asarray(seg, dtype=np.int32).reshape(self.height, self.width) if segmentation else None
        return rgba, zbuf, seg_out


def render_view(
    client: int, eye, target, *, size=CHASE_SIZE, fov: float = 60.0, renderer: int = p.ER_TINY_RENDERER
) -> np.ndarray:
    """A view from ``eye`` towards ``target`` (m), z up: ``[height, width, 3]`` uint8 for ``size = (w, h)``."""
    w, h = size
    view = p.computeViewMatrix(tuple(eye), tuple(target), (0, 0, 1), physicsClientId=client)
    proj = p.computeProjectionMatrixFOV(fov=fov, aspect=w / h, nearVal=0.05, farVal=30.0)
    _, _, rgba, _, _ = p.getCameraImage(
        w,
        h,
        viewMatrix=view,
        projectionMatrix=proj,
        renderer=renderer,
        flags=p.ER_NO_SEGMENTATION_MASK,
        physicsClientId=client,
        **LIGHT,
    )
    return np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[..., :3].copy()


def render_chase(client: int, position, renderer: int = p.ER_TINY_RENDERER) -> np.ndarray:
    """A third-person view from behind and above ``position``: ``[240, 320, 3]`` uint8."""
    x, y, z = position
    eye = (max(x - 2.0, SHELL_X0 + 0.3), 0.5 * y, z + 0.8)  # behind and above, inside the shell
    return render_view(client, eye, (x + 2.0, y, z - 0.2), renderer=renderer)
