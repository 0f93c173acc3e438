"""Builds the corridor in a pybullet client: shell, textures, obstacles, UAV and chase marker.

Every call passes ``physicsClientId``; bodies are static (mass 0) and the UAV is kinematic, so
pybullet is used for geometry, contact queries and rendering, not for dynamics.
"""

from __future__ import annotations

import functools
import os
import tempfile
from dataclasses import dataclass

import numpy as np
import pybullet as p

from torchrl_vaenav.sim.geometry import CORRIDOR_HEIGHT, CORRIDOR_LENGTH, HALF_WIDTH
from torchrl_vaenav.sim.layouts import N_TEXTURE_STYLES, Layout

SHELL_X0 = -2.0  # m: the shell starts behind the start line ...
SHELL_X1 = CORRIDOR_LENGTH + 3.0  # ... and ends with an end wall beyond the finish line (SimConfig.end_wall_x)
SHELL_THICKNESS = 0.1  # m
CELL = 1.0  # m, size of a checker cell on walls, floor and ceiling
SEGMENT = 4.0  # m: the shell is cut into 4 m pieces; TinyRenderer fills long triangles slowly
PARKED = (0.0, 0.0, -50.0)  # where the UAV's collision body and the chase marker wait, out of every view

# (wall colours a/b, floor a/b, ceiling a/b) per texture style, RGB 0..255
_STYLES = (
    ((200, 200, 200), (120, 120, 130), (150, 110, 80), (90, 60, 40), (235, 235, 235), (190, 190, 200)),
    ((190, 170, 140), (110, 90, 70), (110, 110, 110), (60, 60, 60), (220, 220, 200), (170, 170, 150)),
    ((150, 180, 200), (70, 90, 120), (170, 160, 120), (100, 90, 60), (230, 230, 240), (180, 180, 200)),
    ((210, 190, 200), (120, 90, 110), (90, 120, 90), (40, 70, 40), (240, 230, 220), (200, 190, 180)),
)
assert len(_STYLES) == N_TEXTURE_STYLES


def _write_tga(path: str, image: np.ndarray) -> None:
    """Write an uncompressed 24-bit TGA (a format pybullet's texture loader reads), atomically."""
    h, w, _ = image.shape
    header = bytes([0, 0, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0, w & 255, w >> 8, h & 255, h >> 8, 24, 0x20])
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "wb") as f:
        f.write(header)
        f.write(np.ascontiguousarray(image[..., ::-1], dtype=np.uint8).tobytes())
    os.replace(tmp, path)


def _checker(cells_u: int, cells_v: int, a, b, px: int = 8) -> np.ndarray:
    """A checker of ``cells_u x cells_v`` cells with a thin grout line: a tiled texture."""
    u = np.arange(cells_u * px) // px
    v = np.arange(cells_v * px) // px
    board = ((u[None, :] + v[:, None]) % 2).astype(bool)
    img = np.where(board[..., None], np.array(a, np.uint8), np.array(b, np.uint8))
    grout = (np.arange(cells_u * px) % px == 0)[None, :] | (np.arange(cells_v * px) % px == 0)[:, None]
    img[grout] = (img[grout] * 0.6).astype(np.uint8)
    return img


@functools.cache
def texture_files(style: int) -> tuple[str, str, str]:
    """Paths of the (wall, floor, ceiling) 2 x 2-cell checker textures of ``style``, written once."""
    wall_a, wall_b, floor_a, floor_b, ceil_a, ceil_b = _STYLES[style]
    folder = os.path.join(tempfile.gettempdir(), f"torchrl_vaenav_textures_{os.getuid()}")
    os.makedirs(folder, exist_ok=True)
    paths = []
    for name, a, b in (("wall", wall_a, wall_b), ("floor", floor_a, floor_b), ("ceiling", ceil_a, ceil_b)):
        path = os.path.join(folder, f"{name}_{style}.tga")
        if not os.path.exists(path):
            _write_tga(path, _checker(2, 2, a, b, px=16))
        paths.append(path)
    return tuple(paths)


def _quad(cid: int, corners, texture: int, inward) -> int:
    """A textured quad facing ``inward``; its 2 x 2 checker repeats every ``2 * CELL`` m.

    TinyRenderer culls back faces, so the corners are ordered to put the front face inward.
    """
    c = np.asarray(corners, dtype=float)
    if np.dot(np.cross(c[1] - c[0], c[3] - c[0]), inward) < 0:
        c = c[[0, 3, 2, 1]]
    u_len = np.linalg.norm(c[1] - c[0]) / (2 * CELL)
    v_len = np.linalg.norm(c[3] - c[0]) / (2 * CELL)
    uvs = [[0, 0], [u_len, 0], [u_len, v_len], [0, v_len]]
    normal = np.cross(c[1] - c[0], c[3] - c[0])
    normal = (normal / np.linalg.norm(normal)).tolist()
    vis = p.createVisualShape(
        p.GEOM_MESH,
        vertices=c.tolist(),
        indices=[0, 1, 2, 0, 2, 3],
        uvs=uvs,
        normals=[normal] * 4,
        physicsClientId=cid,
    )
    body = p.createMultiBody(0, -1, vis, physicsClientId=cid)
    p.changeVisualShape(
        body, -1, textureUniqueId=texture, rgbaColor=(1, 1, 1, 1), specularColor=(0, 0, 0), physicsClientId=cid
    )
    return body


def _box(cid: int, centre, half_extents, rgba, *, collision: bool) -> int:
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half_extents, rgbaColor=rgba, physicsClientId=cid)
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half_extents, physicsClientId=cid) if collision else -1
    return p.createMultiBody(0, col, vis, basePosition=centre, physicsClientId=cid)


@dataclass
class World:
    """Body ids of one built corridor."""

    client: int
    layout: Layout
    shell: list[int]
    obstacle_bodies: list[list[int]]  # per slot
    body_to_slot: dict[int, int]
    uav: int
    marker: int
    meshes: bool = True
    end_x: float = SHELL_X1  # the end wall's x (m)

    def remove_obstacles(self) -> None:
        for bodies in self.obstacle_bodies:
            for b in bodies:
                p.removeBody(b, physicsClientId=self.client)
        self.obstacle_bodies = []
        self.body_to_slot = {}


def _panel(cid: int, corners, texture: int, inward) -> int:
    """The box version of :func:`_quad` (the texture spans the whole face), for the EGL renderer,
    whose plugin cannot draw meshes given by vertices."""
    c = np.asarray(corners, dtype=float)
    lo, hi = c.min(axis=0), c.max(axis=0)
    t = SHELL_THICKNESS
    offset = -np.asarray(inward, dtype=float) * t
    half = np.maximum((hi - lo) / 2, t)
    body = _box(cid, ((lo + hi) / 2 + offset).tolist(), half.tolist(), (1, 1, 1, 1), collision=False)
    p.changeVisualShape(body, -1, textureUniqueId=texture, specularColor=(0, 0, 0), physicsClientId=cid)
    return body


def build_shell(cid: int, style: int, *, meshes: bool = True, end_x: float = SHELL_X1) -> list[int]:
    """Floor, ceiling and side walls (1 m checker cells: depth cues by perspective), back and end walls.

    ``meshes=False`` builds the surfaces from textured boxes instead (for the EGL renderer); the end wall
    stands at ``end_x`` (m).
    """
    wall_tex, floor_tex, ceil_tex = (p.loadTexture(f, physicsClientId=cid) for f in texture_files(style))
    x0, x1, w, h = SHELL_X0, end_x, HALF_WIDTH, CORRIDOR_HEIGHT
    _quad_or_panel = _quad if meshes else _panel
    bodies = []
    for a in np.arange(x0, x1, SEGMENT):
        b = min(a + SEGMENT, x1)
        bodies += [
            _quad_or_panel(cid, [(a, -w, 0), (b, -w, 0), (b, w, 0), (a, w, 0)], floor_tex, (0, 0, 1)),
            _quad_or_panel(cid, [(a, -w, h), (b, -w, h), (b, w, h), (a, w, h)], ceil_tex, (0, 0, -1)),
            _quad_or_panel(cid, [(a, w, 0), (b, w, 0), (b, w, h), (a, w, h)], wall_tex, (0, -1, 0)),
            _quad_or_panel(cid, [(a, -w, 0), (b, -w, 0), (b, -w, h), (a, -w, h)], wall_tex, (0, 1, 0)),
        ]
    t = SHELL_THICKNESS
    for x, rgba in ((x0 - t, (0.3, 0.3, 0.35, 1)), (x1 + t, (0.35, 0.45, 0.35, 1))):
        body = _box(cid, (x, 0, h / 2), (t, w, h / 2), rgba, collision=False)
        p.changeVisualShape(body, -1, specularColor=(0, 0, 0), physicsClientId=cid)
        bodies.append(body)
    return bodies


def build_obstacles(cid: int, layout: Layout) -> tuple[list[list[int]], dict[int, int]]:
    """One static body per box or sphere; returns bodies per slot and the body-to-slot map."""
    per_slot, body_to_slot = [], {}
    for obstacle in layout.obstacles:
        bodies = []
        for box in obstacle.boxes:
            bodies.append(_box(cid, box.centre, box.half_extents, obstacle.colour, collision=True))
        if obstacle.sphere is not None:
            s = obstacle.sphere
            vis = p.createVisualShape(p.GEOM_SPHERE, radius=s.radius, rgbaColor=obstacle.colour, physicsClientId=cid)
            col = p.createCollisionShape(p.GEOM_SPHERE, radius=s.radius, physicsClientId=cid)
            bodies.append(p.createMultiBody(0, col, vis, basePosition=(obstacle.x, s.y, s.z), physicsClientId=cid))
        specular = (1.0, 1.0, 1.0) if obstacle.spec.specular else (0.0, 0.0, 0.0)
        for b in bodies:
            p.changeVisualShape(b, -1, specularColor=specular, physicsClientId=cid)
            body_to_slot[b] = obstacle.slot
        per_slot.append(bodies)
    return per_slot, body_to_slot


def build_world(cid: int, layout: Layout, *, uav_radius: float, meshes: bool = True, end_x: float = SHELL_X1) -> World:
    """Build the shell (its end wall at ``end_x``), the obstacles, the UAV's collision sphere and the chase-view
    marker."""
    shell = build_shell(cid, layout.texture_style, meshes=meshes, end_x=end_x)
    per_slot, body_to_slot = build_obstacles(cid, layout)
    col = p.createCollisionShape(p.GEOM_SPHERE, radius=uav_radius, physicsClientId=cid)
    # TinyRenderer draws the collision shape of a body without a visual one, so the UAV's sphere
    # waits at PARKED and visits the UAV's position only for contact queries.
    uav = p.createMultiBody(0, col, -1, basePosition=PARKED, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_SPHERE, radius=uav_radius, rgbaColor=(0.9, 0.1, 0.1, 1), physicsClientId=cid)
    marker = p.createMultiBody(0, -1, vis, basePosition=PARKED, physicsClientId=cid)
    return World(cid, layout, shell, per_slot, body_to_slot, uav, marker, meshes, end_x)


def set_layout(world: World, layout: Layout) -> None:
    """Swap the obstacles (and the shell when the texture style changes) for ``layout``."""
    cid = world.client
    world.remove_obstacles()
    if layout.texture_style != world.layout.texture_style:
        for b in world.shell:
            p.removeBody(b, physicsClientId=cid)
        world.shell = build_shell(cid, layout.texture_style, meshes=world.meshes, end_x=world.end_x)
    world.obstacle_bodies, world.body_to_slot = build_obstacles(cid, layout)
    world.layout = layout
