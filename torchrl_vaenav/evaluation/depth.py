"""How well a VAE reconstructs depth, obstacle by obstacle: the error table and the figure."""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_vaenav import keys
from torchrl_vaenav.checkpoint import atomic_write
from torchrl_vaenav.evaluation.depth_maps import depth_colorbar, show_depth
from torchrl_vaenav.models import ConvVAE


@torch.no_grad()
def depth_error_by_obstacle(
    vae: ConvVAE,
    data: TensorDict,
    *,
    far: float = 10.0,
    within_m: float = 4.0,
    batch_size: int = 256,
    depth_range: float | None = None,
) -> dict[int, dict]:
    """Mean absolute depth error (m) of frames whose next obstacle lies within ``within_m`` ahead; against the
    true depth clipped at ``depth_range`` (m) if given, for a VAE fitted to reconstruct that (``VAELoss``)."""
    out = {}
    for obstacle in sorted(set(data[keys.NEXT_OBSTACLE].tolist()) - {0}):
        mask = (data[keys.NEXT_OBSTACLE] == obstacle) & (data[keys.AHEAD] <= within_m)
        subset = data[mask]
        if subset.numel() == 0:
            continue
        errors = []
        for chunk in subset.split(batch_size):
            pred = vae.decoder(vae.encode(chunk[keys.PIXELS]))
            truth = chunk[keys.DEPTH] if depth_range is None else chunk[keys.DEPTH].clamp(max=depth_range / far)
            errors.append((pred - truth).abs().mean((-3, -2, -1)) * far)
        errors = torch.cat(errors)
        out[obstacle] = {"frames": subset.numel(), "depth_error_m": errors.mean().item()}
    return out


@torch.no_grad()
def depth_figure(
    vae: ConvVAE,
    data: TensorDict,
    path,
    *,
    far: float = 10.0,
    ahead_m: tuple[float, float] = (1.0, 3.0),
    depth_range: float | None = None,
) -> Path:
    """Save a figure: per obstacle, one frame with the obstacle ``ahead_m`` (m) ahead: its RGB, true depth and
    the VAE's depth, both depth maps in :data:`~torchrl_vaenav.evaluation.depth_maps.DEPTH_CMAP` over
    0 m .. ``far`` with a colour bar in metres. ``data`` holds normalised depth (``depth / far``), as the env
    gives it. ``depth_range`` (m): the true depth shown clipped at that range, as a VAE fitted with
    ``VAELoss(depth_range=...)`` learned it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    for obstacle in sorted(set(data[keys.NEXT_OBSTACLE].tolist()) - {0}):
        mask = (
            (data[keys.NEXT_OBSTACLE] == obstacle) & (data[keys.AHEAD] >= ahead_m[0]) & (data[keys.AHEAD] <= ahead_m[1])
        )
        idx = torch.nonzero(mask).flatten()
        if len(idx):
            rows.append((obstacle, data[idx[len(idx) // 2]]))
    if not rows:
        raise ValueError(f"no frame with an obstacle {ahead_m[0]:g}-{ahead_m[1]:g} m ahead in the data")
    fig, axes = plt.subplots(len(rows), 3, figsize=(10, 1.3 * len(rows) + 0.4), squeeze=False)
    for (obstacle, frame), ax in zip(rows, axes, strict=True):
        pred = vae.decoder(vae.encode(frame[keys.PIXELS]))
        ax[0].imshow(frame[keys.PIXELS].permute(1, 2, 0).numpy())
        truth = frame[keys.DEPTH][0] if depth_range is None else frame[keys.DEPTH][0].clamp(max=depth_range / far)
        image = show_depth(ax[1], far * truth.numpy(), far=far)
        show_depth(ax[2], far * pred[0].numpy(), far=far)
        ax[0].set_ylabel(f"O{obstacle}", rotation=0, labelpad=14)
        for a in ax:
            a.set_xticks([])
            a.set_yticks([])
    truth_title = "true depth" if depth_range is None else f"true depth, clipped at {depth_range:g} m"
    for a, title in zip(axes[0], ("RGB", truth_title, "VAE depth"), strict=True):
        a.set_title(title)
    depth_colorbar(fig, image, list(axes[:, 1:].flat), fraction=0.03, pad=0.02)
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120))
    finally:
        plt.close(fig)
