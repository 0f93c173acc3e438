"""A test flight as a video: the UAV's camera, the VAE's predicted depth (VAE models) and the true depth with
a colour bar in metres, a chase view, and the track so far from above and from the side.

A GIF always (Pillow); an MP4 beside it through imageio's FFMPEG writer when the ``video`` extra is installed
(``pip install "torchrl_vaenav[video]"``: imageio and imageio-ffmpeg, which ships its own ffmpeg).

    from torchrl_vaenav.agent_io import load_agent
    from torchrl_vaenav.evaluation.video import record_flight
    record_flight(load_agent("artifacts/stm_quick/agent.pt"), "flight.gif", mp4="flight.mp4", layout="train")
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from torchrl_vaenav import keys
from torchrl_vaenav.checkpoint import atomic_write
from torchrl_vaenav.evaluation.depth_maps import depth_bar_image, depth_rgb
from torchrl_vaenav.sim.geometry import CORRIDOR_HEIGHT, CORRIDOR_LENGTH, HALF_WIDTH

PANEL_H = 144  # every camera-sized panel is scaled to this height
BAR_W = 44  # the depth colour bar beside the depth panels
TRACK_X = (-1.0, CORRIDOR_LENGTH + 1.5)  # m of corridor the track map shows, start line near the bottom
VIDEO_EXTRA = "video"  # the pyproject extra that brings the MP4 writer


def _fit(image: np.ndarray, height: int = PANEL_H) -> np.ndarray:
    from PIL import Image

    h, w = image.shape[:2]
    return np.asarray(Image.fromarray(image).resize((max(1, round(w * height / h)), height), Image.NEAREST))


def _label(image: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(image)
    ImageDraw.Draw(im).text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(im)


def track_map(layout, positions: Sequence[Sequence[float]], *, height: int = 3 * PANEL_H) -> np.ndarray:
    """The corridor from above (left strip: y across, left wall on the left) and from the side (right strip:
    z across, floor on the left), the flight running up the image: ``[height, width, 3]`` uint8.

    ``layout``: the corridor's :class:`~torchrl_vaenav.sim.layouts.Layout` (its obstacles are drawn in their
    colours; in the view from above, parts that leave a way over or under are drawn faded); ``positions``:
    the UAV's ``(x, y, z)`` so far (m), drawn as a line ending in a dot.
    """
    from PIL import Image, ImageDraw

    header, margin, gap = 14, 4, 6
    scale = (height - header - margin) / (TRACK_X[1] - TRACK_X[0])  # px per m
    if scale < 2:
        least = header + margin + 2 * (TRACK_X[1] - TRACK_X[0])
        raise ValueError(f"a track map needs at least {least:.0f} pixels of height (2 per m), got {height}")
    strip = round(2 * HALF_WIDTH * scale)
    width = 2 * margin + 2 * strip + gap
    left = (margin, margin + strip + gap)  # the strips' left edges: from above, from the side
    im = Image.new("RGB", (width, height), (0, 0, 0))
    draw = ImageDraw.Draw(im)

    def row(x: float) -> float:
        return height - margin - (x - TRACK_X[0]) * scale

    def across(view: int, value: float) -> float:  # y (from above, left wall left) or z (from the side)
        return left[view] + (HALF_WIDTH - value if view == 0 else value) * scale

    for view in (0, 1):
        draw.rectangle([left[view], row(TRACK_X[1]), left[view] + strip - 1, row(TRACK_X[0])], fill=(48, 48, 48))
        draw.text((left[view] + 2, 1), ("top", "side")[view], fill=(255, 255, 255))
        for x in (0.0, CORRIDOR_LENGTH):  # start and finish lines
            draw.line([left[view], row(x), left[view] + strip - 1, row(x)], fill=(130, 130, 130))
    for obstacle in layout.obstacles:
        colour = tuple(round(255 * c) for c in obstacle.colour[:3])
        faded = tuple(round(0.45 * c + 0.55 * 48) for c in colour)
        for box in obstacle.boxes:
            r = box.rect
            full = r.z0 <= 0.0 and r.z1 >= CORRIDOR_HEIGHT
            top, bottom = row(box.x1), row(box.x0)
            ys = sorted((across(0, r.y0), across(0, r.y1)))
            draw.rectangle([ys[0], top, ys[1], bottom], fill=colour if full else faded)
            draw.rectangle([across(1, r.z0), top, across(1, r.z1), bottom], fill=colour)
        if obstacle.sphere is not None:
            s, rad = obstacle.sphere, obstacle.sphere.radius * scale
            for centre in (across(0, s.y), across(1, s.z)):
                draw.ellipse([centre - rad, row(obstacle.x) - rad, centre + rad, row(obstacle.x) + rad], fill=colour)
        draw.text((left[0] + 1, row(obstacle.x1) - 11), f"O{obstacle.id}", fill=(235, 235, 235))
    points = np.asarray(positions, dtype=float).reshape(-1, 3)
    for view, coord in ((0, 1), (1, 2)):
        line = [(across(view, p[coord]), row(p[0])) for p in points]
        if len(line) > 1:
            draw.line(line, fill=(255, 255, 255), width=2)
        if line:
            cx, cy = line[-1]
            draw.ellipse([cx - 3, cy - 3, cx + 3, cy + 3], fill=(230, 40, 40))
    return np.asarray(im)


def compose_frame(
    pixels, depth, chase, predicted=None, *, far: float = 10.0, track=None, caption: str = ""
) -> np.ndarray:
    """One video frame, ``PANEL_H`` rows per camera panel: on the left the camera, the VAE's depth (when
    ``predicted``) and the true depth, stacked, with a depth colour bar in metres beside the depth panels;
    then the chase view at the height of that column, then ``track`` (a :func:`track_map` of that height).

    ``depth`` and ``predicted``: ``[H, W]`` depth over the far plane, in [0, 1], as the env gives it;
    ``far``: the far plane (m).
    """
    maps = []
    if predicted is not None:
        maps.append(_label(_fit(depth_rgb(far * np.asarray(predicted), far=far)), "VAE depth"))
    maps.append(_label(_fit(depth_rgb(far * np.asarray(depth), far=far)), "true depth"))
    maps = np.concatenate(maps, axis=0)
    maps = np.concatenate([maps, depth_bar_image(maps.shape[0], far=far, width=BAR_W)], axis=1)
    camera = _label(_fit(np.ascontiguousarray(pixels)), "camera")
    camera = np.concatenate([camera, np.zeros((camera.shape[0], BAR_W, 3), np.uint8)], axis=1)
    left = np.concatenate([camera, maps], axis=0)
    parts = [left, _label(_fit(chase, left.shape[0]), caption or "chase view")]
    if track is not None:
        if track.shape[0] != left.shape[0]:
            raise ValueError(f"track must be {left.shape[0]} rows high (the camera column), got {track.shape[0]}")
        parts.append(track)
    return np.concatenate(parts, axis=1)


def write_gif(frames: Sequence[np.ndarray], path: str | Path, *, fps: float) -> Path:
    """``frames`` (``[H, W, 3]`` uint8) as a looping GIF playing at ``fps`` frames per second."""
    from PIL import Image

    if not frames:
        raise ValueError("no frames to write")
    images = [Image.fromarray(f) for f in frames]
    return atomic_write(
        path,
        lambda tmp: images[0].save(
            tmp, format="GIF", save_all=True, append_images=images[1:], duration=1000.0 / fps, loop=0
        ),
    )


def _ffmpeg_writer():
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the FFMPEG plugin's binary; imageio alone cannot write MP4)
    except ImportError as err:
        raise ImportError(
            f"writing an MP4 needs imageio and imageio-ffmpeg ({err.name} is missing): "
            f'pip install "torchrl_vaenav[{VIDEO_EXTRA}]"'
        ) from None
    return imageio


def check_mp4_writer() -> None:
    """Raise ``ImportError`` naming the extra to install when the MP4 writer is missing."""
    _ffmpeg_writer()


def write_mp4(frames: Sequence[np.ndarray], path: str | Path, *, fps: float) -> Path:
    """``frames`` (``[H, W, 3]`` uint8, even height and width) as an H.264 MP4 (yuv420p, plays in browsers)
    through imageio's FFMPEG writer. Raises ``ImportError`` naming the extra when that writer is missing."""
    imageio = _ffmpeg_writer()
    if not frames:
        raise ValueError("no frames to write")
    h, w = frames[0].shape[:2]
    if h % 2 or w % 2:
        raise ValueError(f"H.264 needs an even frame size, got {h} x {w}")

    def write(tmp: str) -> None:
        with imageio.get_writer(
            tmp, format="FFMPEG", fps=fps, codec="libx264", pixelformat="yuv420p", macro_block_size=2, quality=8
        ) as writer:
            for frame in frames:
                writer.append_data(frame)

    return atomic_write(path, write)


def record_flight(
    agent,
    path: str | Path,
    *,
    mp4: str | Path | None = None,
    layout="train",
    seed: int = 20_000,
    layout_seed: int | None = None,
    max_steps: int | None = None,
    fps: float | None = None,
) -> dict:
    """Fly ``agent`` (a :class:`~torchrl_vaenav.agent_io.LoadedAgent`) once, deterministically, and write a GIF
    to ``path`` and, when ``mp4`` is given, the same frames as an MP4 (see :func:`write_mp4`).

    Returns the flight's events (distance, obstacles passed, collision, side collision, success), the
    number of frames written and the paths. ``fps`` defaults to the control rate, so both play in real time.
    """
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"record_flight writes a GIF; give a path ending in .gif, got {path.name!r}")
    if mp4 is not None:
        mp4 = Path(mp4)
        if mp4.suffix.lower() != ".mp4":
            raise ValueError(f"mp4 must be a path ending in .mp4, got {mp4.name!r}")
        check_mp4_writer()  # before the flight, not after it
    env = agent.make_env(seed=seed, layout=layout, layout_seed=layout_seed)
    base = env.base_env if hasattr(env, "base_env") else env
    cap = base.config.step_cap if max_steps is None else max_steps
    if cap < 1:
        raise ValueError(f"max_steps must be at least 1, got {max_steps}")
    frames, track, last = [], [], None
    try:
        env.set_seed(seed)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = env.reset()
            for step in range(cap):
                pixels = td[keys.PIXELS]
                predicted = None
                if agent.vae is not None:
                    predicted = agent.vae(pixels.unsqueeze(0), sample=False)[0][0, 0].numpy()
                track.append(base.sim.position.copy())
                caption = f"t={step / base.config.control_hz:4.1f}s  x={track[-1][0]:5.2f} m"
                frames.append(
                    compose_frame(
                        pixels.permute(1, 2, 0).numpy(),
                        td[keys.DEPTH][0].numpy(),
                        base.sim.render_chase(),
                        predicted,
                        far=base.config.far,
                        track=track_map(base.sim.layout, track, height=(3 if predicted is not None else 2) * PANEL_H),
                        caption=caption,
                    )
                )
                td = env.step(agent.actor(td))
                last = td["next"]
                if last["done"].item():
                    break
                td = step_mdp(td)
    finally:
        env.close()
    fps = fps or base.config.control_hz
    write_gif(frames, path, fps=fps)
    if mp4 is not None:
        write_mp4(frames, mp4, fps=fps)
    events = {k: last[k].item() for k in (keys.DISTANCE, keys.OBSTACLES_PASSED, keys.SIDE_COLLISION, keys.SUCCESS)}
    events[keys.COLLIDED_OBSTACLE] = int(last[keys.COLLIDED_OBSTACLE].item())
    return {**events, "frames": len(frames), "path": str(path), "mp4": None if mp4 is None else str(mp4)}
