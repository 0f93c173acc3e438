"""One look for depth maps in every figure and video: one colour map over one range, 0 m to the camera's far
plane, with a colour bar in metres.

Near is bright and the far plane black (``magma_r``), so an obstacle ahead stands out against the corridor.

    >>> import numpy as np
    >>> depth_rgb(np.array([[0.0, 10.0]]), far=10.0).shape
    (1, 2, 3)
"""

from __future__ import annotations

import numpy as np

DEPTH_CMAP = "magma_r"
DEPTH_LABEL = "depth (m)"


def _check_far(far: float) -> None:
    if not far > 0:
        raise ValueError(f"far must be a positive distance (m), got {far}")


def depth_rgb(depth_m: np.ndarray, *, far: float) -> np.ndarray:
    """Depth ``[H, W]`` (m) -> ``[H, W, 3]`` uint8 RGB in :data:`DEPTH_CMAP`, 0 m .. ``far`` (m, clipped)."""
    import matplotlib

    _check_far(far)
    rgb = matplotlib.colormaps[DEPTH_CMAP](np.clip(np.asarray(depth_m, dtype=float) / far, 0.0, 1.0))[..., :3]
    return (255 * rgb).round().astype(np.uint8)


def show_depth(ax, depth_m: np.ndarray, *, far: float):
    """Draw depth ``[H, W]`` (m) on a matplotlib ``ax`` over 0 m .. ``far``; returns the image for a colour bar."""
    _check_far(far)
    return ax.imshow(np.asarray(depth_m), cmap=DEPTH_CMAP, vmin=0.0, vmax=far)


def depth_colorbar(fig, image, ax, **kwargs):
    """The colour bar of a :func:`show_depth` image beside ``ax`` (one axes or a list), labelled in metres."""
    bar = fig.colorbar(image, ax=ax, **kwargs)
    bar.set_label(DEPTH_LABEL, fontsize=8)
    bar.ax.tick_params(labelsize=7)
    return bar


def depth_bar_image(height: int, *, far: float, width: int = 44, ticks: int = 3) -> np.ndarray:
    """A vertical colour bar for video frames: ``[height, width, 3]`` uint8, near (0 m) at the top, with
    ``ticks`` labels in metres from 0 to ``far``."""
    from PIL import Image, ImageDraw

    _check_far(far)
    if height < 40 or width < 30:
        raise ValueError(f"a depth bar needs at least 40 x 30 pixels (height x width), got {height} x {width}")
    if ticks < 2:
        raise ValueError(f"ticks must be at least 2 (both ends), got {ticks}")
    top, bottom, bar_w = 19, height - 6, 10
    ramp = np.linspace(0.0, far, bottom - top)[:, None].repeat(bar_w, axis=1)
    image = np.zeros((height, width, 3), np.uint8)
    image[top:bottom, 2 : 2 + bar_w] = depth_rgb(ramp, far=far)
    im = Image.fromarray(image)
    draw = ImageDraw.Draw(im)
    draw.text((1, 1), "depth m", fill=(255, 255, 255))
    for k in range(ticks):
        value = far * k / (ticks - 1)
        y = top + round((bottom - top - 1) * k / (ticks - 1))
        draw.line([(2 + bar_w, y), (4 + bar_w, y)], fill=(255, 255, 255))
        draw.text((8 + bar_w, max(0, min(y - 5, height - 12))), f"{value:g}", fill=(255, 255, 255))
    return np.asarray(im)
