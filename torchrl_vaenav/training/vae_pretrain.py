"""Fit the VAE alone on corridor frames: collection, training, and depth error per obstacle.

Useful on its own (does the perception see the obstacles?) and as a warm-up before RL.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from tqdm.auto import tqdm

from torchrl_vaenav import keys
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.objectives import VAELoss
from torchrl_vaenav.sim import CorridorSim, ReferencePolicy
from torchrl_vaenav.sim.geometry import CORRIDOR_HEIGHT, CORRIDOR_LENGTH, HALF_WIDTH
from torchrl_vaenav.sim.layouts import LayoutSpec

NEXT_OBSTACLE, AHEAD = keys.NEXT_OBSTACLE, keys.AHEAD  # what collect_frames adds to each frame


def collect_frames(
    frames: int,
    *,
    layout: LayoutSpec = "train",
    layout_seed: int | None = None,
    seed: int = 0,
    action_noise: float = 0.5,
    progress: bool = True,
) -> TensorDict:
    """Fly the reference policy with Gaussian action noise (std ``action_noise``) and keep every frame.

    The noise makes flights wander and sometimes crash, so frames cover near misses and varied
    positions, not only the scripted line. ``layout_seed`` fixes a ``random`` or ``shuffled`` corridor
    (``layout="random", layout_seed=3002`` is the corridor ``random-3002``); without it such a layout is
    drawn anew at every reset.

    Returns:
        A TensorDict of ``frames`` entries: ``pixels`` [3, 72, 178] uint8, ``depth`` [1, 72, 178]
        float32 in [0, 1], ``next_obstacle`` int64 and ``ahead_m`` float32.
    """
    if frames < 1:
        raise ValueError(f"frames must be at least 1, got {frames}")
    sim = CorridorSim(layout=layout, layout_seed=layout_seed, seed=seed)
    policy, rng = ReferencePolicy(), np.random.default_rng(seed)
    far, radius = sim.config.far, sim.config.uav_radius
    pixels, depth, nxt, ahead = [], [], [], []
    obs = sim.reset()
    bar = tqdm(total=frames, desc="collecting frames", disable=not progress, leave=False)
    while len(pixels) < frames:
        x = sim.position[0]
        upcoming = [o for o in sim.layout.obstacles if o.x1 + radius >= x]
        pixels.append(obs.pixels.transpose(2, 0, 1))
        depth.append(obs.depth[None] / far)
        nxt.append(upcoming[0].id if upcoming else 0)
        ahead.append(upcoming[0].x0 - x if upcoming else np.inf)
        bar.update(1)
        action = policy(sim) + rng.normal(0.0, action_noise, size=2).astype(np.float32)
        obs = sim.step(np.clip(action, -1, 1))[0]
        if sim.done:
            obs = sim.reset()
    bar.close()
    sim.close()
    return TensorDict(
        {
            keys.PIXELS: torch.from_numpy(np.stack(pixels)),
            keys.DEPTH: torch.from_numpy(np.stack(depth)),
            NEXT_OBSTACLE: torch.tensor(nxt),
            AHEAD: torch.tensor(ahead, dtype=torch.float32),
        },
        batch_size=[frames],
    )


def collect_pose_frames(
    frames: int,
    *,
    layout: LayoutSpec = "train",
    seed: int = 0,
    new_layout_every: int = 50,
    progress: bool = True,
) -> TensorDict:
    """Render the camera from poses drawn uniformly over the free space of the whole corridor (x in [0, 36) m,
    y and z across it), with no policy flying: every obstacle is seen from every distance equally often.

    For a layout drawn at each reset (``random``, ``shuffled``) a new corridor is drawn every
    ``new_layout_every`` frames. Returns the same entries as :func:`collect_frames`.
    """
    if frames < 1:
        raise ValueError(f"frames must be at least 1, got {frames}")
    if new_layout_every < 1:
        raise ValueError(f"new_layout_every must be at least 1, got {new_layout_every}")
    sim = CorridorSim(layout=layout, seed=seed)
    rng = np.random.default_rng(seed)
    far, radius = sim.config.far, sim.config.uav_radius
    pixels, depth, nxt, ahead = [], [], [], []
    bar = tqdm(total=frames, desc="rendering poses", disable=not progress, leave=False)
    while len(pixels) < frames:
        if len(pixels) % new_layout_every == 0:
            sim.reset()
        position = rng.uniform((0.0, -HALF_WIDTH, 0.0), (CORRIDOR_LENGTH, HALF_WIDTH, CORRIDOR_HEIGHT))
        if not sim.is_free(position):
            continue
        rgb, d = sim.render_camera(position)
        x = position[0]
        upcoming = [o for o in sim.layout.obstacles if o.x1 + radius >= x]
        pixels.append(rgb.transpose(2, 0, 1))
        depth.append(d[None] / far)
        nxt.append(upcoming[0].id if upcoming else 0)
        ahead.append(upcoming[0].x0 - x if upcoming else np.inf)
        bar.update(1)
    bar.close()
    sim.close()
    return TensorDict(
        {
            keys.PIXELS: torch.from_numpy(np.stack(pixels)),
            keys.DEPTH: torch.from_numpy(np.stack(depth).astype(np.float32)),
            NEXT_OBSTACLE: torch.tensor(nxt),
            AHEAD: torch.tensor(ahead, dtype=torch.float32),
        },
        batch_size=[frames],
    )


@dataclass
class FitResult:
    losses: list[float]
    depth_errors_m: list[float]


def fit_vae(
    vae: ConvVAE,
    data: TensorDict,
    *,
    updates: int,
    batch_size: int = 64,
    lr: float = 1e-3,
    beta: float = 1.0,
    far: float = 10.0,
    depth_range: float | None = None,
    seed: int = 0,
    progress: bool = True,
) -> FitResult:
    """Train ``vae`` with :class:`~torchrl_vaenav.objectives.VAELoss` on minibatches of ``data``.

    The frames go into a TorchRL ``TensorDictReplayBuffer``, as they do during RL training. ``depth_range`` (m):
    reconstruct the depth clipped at that range (``VAELoss``'s option).
    """
    if updates < 1 or batch_size < 1 or lr <= 0:
        raise ValueError(f"updates, batch_size and lr must be positive, got {updates}, {batch_size}, {lr}")
    if batch_size > data.numel():
        raise ValueError(f"batch_size {batch_size} exceeds the {data.numel()} frames collected")
    torch.manual_seed(seed)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(data.numel()), batch_size=batch_size)
    buffer.extend(data.select(keys.PIXELS, keys.DEPTH))
    loss_fn = VAELoss(vae, beta=beta, far=far, depth_range=depth_range)
    optim = torch.optim.Adam(vae.parameters(), lr=lr)
    result = FitResult([], [])
    bar = tqdm(range(updates), desc="fitting the VAE", disable=not progress, leave=False)
    for _ in bar:
        out = loss_fn(buffer.sample())
        optim.zero_grad()
        out["loss"].backward()
        optim.step()
        result.losses.append(out["loss"].item())
        result.depth_errors_m.append(out["depth_error_m"].item())
        bar.set_postfix(loss=f"{result.losses[-1]:.1f}", depth_err_m=f"{result.depth_errors_m[-1]:.3f}")
    return result
