"""Training curves like the paper's Figures 10-13, from the CSV scalars every run logs.

Each run directory (or its copy under ``results/``) holds ``csv/scalars/train/average_reward_of_20_flights.csv``
and ``.../average_distance_last_20_flights.csv`` (``frames,value`` rows, written by
:class:`~torchrl_vaenav.run_logs.RunLogger` beside the offline wandb run). A model's seeds are put
on one grid of env frames (linear interpolation inside the range every seed covers); the figure draws
their mean and a band from the lowest to the highest seed.

Also: where training flights stop, per obstacle slot (:func:`obstacle_progress`), and the study's depth error
against avoidance, per obstacle (:func:`depth_avoidance_figure`).
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from torchrl_vaenav.checkpoint import atomic_write
from torchrl_vaenav.run_logs import read_scalars

REWARD = "train/average_reward_of_20_flights"
DISTANCE = "train/average_distance_last_20_flights"
PANELS = (
    (REWARD, "average reward of every 20 flights"),
    (DISTANCE, "average distance of the last 20 flights (m)"),
)


def seed_curves(runs: Sequence[str | Path], name: str, points: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """``(frames, values[seed, point])`` of one scalar over several runs of one model."""
    if not runs:
        raise ValueError("no runs given")
    series = []
    for run in runs:
        rows = read_scalars(run).get(name)
        if not rows:
            raise KeyError(f"{run}: no {name!r} scalar was logged")
        steps, values = np.array(rows, dtype=float).T
        series.append((steps, values))
    lo = max(s[0] for s, _ in series)
    hi = min(s[-1] for s, _ in series)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    return grid, np.stack([np.interp(grid, s, v) for s, v in series])


def smoothing_note(smooth: int, points: int) -> str:
    """How :func:`training_curves` smooths, in words, for the figure itself."""
    if smooth <= 1:
        return "no smoothing"
    return (
        f"smoothing: running mean over {smooth} of {points} grid points spanning each model's frames "
        f"({100 * smooth / points:.1f}% of its range), per seed, before the mean"
    )


def short_groups(ends: Mapping[str, float], *, ratio: float = 0.5) -> list[str]:
    """The models whose curves end before ``ratio`` of the longest: drawn again in a zoomed row."""
    longest = max(ends.values())
    return [label for label, end in ends.items() if end < ratio * longest]


def training_curves(
    groups: Mapping[str, Sequence[str | Path]],
    path: str | Path,
    *,
    title: str = "",
    footnote: str = "",
    smooth: int = 5,
    points: int = 200,
) -> Path:
    """Figures 10-13 in one PNG: per model (``{label: [run dirs, one per seed]}``), the mean over seeds
    and a min-max band, for the average reward of every 20 flights and the average distance of the last 20.

    ``smooth``: width of a running mean over the ``points`` grid points of each model (1 = none), applied per
    seed before the mean; the figure states it. When some models were trained for less than half the frames
    of the longest (:func:`short_groups`), a second row shows every model over their range only, so their
    curves are not crushed into the origin of the first.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not groups:
        raise ValueError("no models given")
    if smooth < 1:
        raise ValueError(f"smooth must be at least 1, got {smooth}")
    kernel = np.ones(smooth) / smooth
    curves = {}  # (scalar, label) -> (x, ys)
    for name, _ in PANELS:
        for label, runs in groups.items():
            x, ys = seed_curves(runs, name, points)
            if smooth > 1 and ys.shape[1] > smooth:
                pad = (smooth // 2, smooth - 1 - smooth // 2)  # edge values, not zeros, at both ends
                ys = np.stack([np.convolve(np.pad(y, pad, mode="edge"), kernel, mode="valid") for y in ys])
            curves[name, label] = (x, ys)
    short = short_groups({label: curves[REWARD, label][0][-1] for label in groups})
    zoom = max(curves[REWARD, label][0][-1] for label in short) if short else None
    rows = 2 if short else 1
    fig, axes = plt.subplots(rows, len(PANELS), figsize=(12, 4.2 * rows), squeeze=False)
    colours = dict(zip(groups, plt.rcParams["axes.prop_cycle"].by_key()["color"] * len(groups), strict=False))
    for row in range(rows):
        for ax, (name, ylabel) in zip(axes[row], PANELS, strict=True):
            for label, runs in groups.items():
                x, ys = curves[name, label]
                if row == 1:  # the zoomed row: every model over the short models' frames only
                    keep = x <= 1.02 * zoom
                    x, ys = x[keep], ys[:, keep]
                if not len(x):
                    continue
                seeds = f"{len(runs)} seed{'s' if len(runs) > 1 else ''}"
                thin = row == 1 and label not in short  # context for the short models, without its band
                ax.plot(
                    x,
                    ys.mean(axis=0),
                    color=colours[label],
                    label=f"{label} ({seeds})",
                    lw=0.9 if thin else 1.5,
                    alpha=0.6 if thin else 1.0,
                )
                if len(runs) > 1 and not thin:
                    ax.fill_between(x, ys.min(axis=0), ys.max(axis=0), color=colours[label], alpha=0.2)
            ax.set_xlabel("env frames")
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlim(0, 1.02 * zoom)
                ax.set_title(f"the first {zoom:,.0f} frames: {', '.join(short)} (thin: the longer runs)", fontsize=9)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("\n".join(t for t in (title, smoothing_note(smooth, points)) if t), fontsize=11)
    if footnote:
        fig.text(0.01, 0.01, footnote, fontsize=7, color="0.35")
    fig.tight_layout(rect=(0, 0.04 / rows if footnote else 0, 1, 1))
    try:
        path = atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110))
    finally:
        plt.close(fig)
    return path


def obstacle_counts(passed: Sequence[int], *, slots: int) -> dict[str, list[int]]:
    """How many flights reached and passed each obstacle slot (1..``slots``), from each flight's count of
    obstacles passed: a flight that passed ``n`` reached slots 1..n+1 and passed slots 1..n."""
    passed = np.asarray(passed, dtype=np.int64)
    if passed.size and (passed.min() < 0 or passed.max() > slots):
        raise ValueError(f"obstacles passed must lie in [0, {slots}], got {passed.min()}..{passed.max()}")
    return {
        "reached": [int((passed >= k - 1).sum()) for k in range(1, slots + 1)],
        "passed": [int((passed >= k).sum()) for k in range(1, slots + 1)],
    }


def obstacle_progress(passed: Sequence[int], path: str | Path, *, slots: int, window: int | None = None) -> Path:
    """Per obstacle slot, the share of training flights that passed it, in consecutive windows of ``window``
    flights (x: the window's last flight; by default a tenth of the flights, between 10 and 100), one line per
    slot: where the flights stop, over training."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    passed = np.asarray(passed, dtype=np.int64)
    if window is None:
        window = max(10, min(100, len(passed) // 10))
    if window < 1:
        raise ValueError(f"window must be at least 1 flight, got {window}")
    ends = np.arange(window, len(passed) + 1, window) if len(passed) >= window else np.array([len(passed)])
    if len(passed) > ends[-1]:
        ends = np.append(ends, len(passed))  # the last, shorter window
    fig, ax = plt.subplots(figsize=(7, 4))
    cmap = plt.get_cmap("viridis")
    for k in range(1, slots + 1):
        share = [100 * float((passed[max(0, e - window) : e] >= k).mean()) if e else 0.0 for e in ends]
        ax.plot(ends, share, marker="o", ms=3, color=cmap((k - 1) / max(slots - 1, 1)), label=f"O{k}")
    ax.set_xlabel(f"training flights (windows of {window})")
    ax.set_ylabel("flights that passed the obstacle (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=min(slots, 9), loc="upper center", bbox_to_anchor=(0.5, -0.18))
    fig.tight_layout()
    try:
        path = atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110))
    finally:
        plt.close(fig)
    return path


def depth_avoidance_figure(
    pairs: Sequence[tuple[str, int, float, float]],
    path: Path,
    *,
    rho: float | None,
    order: Sequence[str] | None = None,
) -> Path:
    """One small panel per obstacle (shared axes), a point per run coloured by its model group: the run's
    depth error near the obstacle (m) against its avoidance rate R_n. ``pairs``: ``(group, obstacle, depth
    error, rate)``; ``rho``: Spearman's rank correlation over all of them, for the title; ``order``: every
    group of the report, in the order :func:`training_curves` was given them, so a group has the same colour
    in both figures (by default the groups of ``pairs``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not pairs:
        raise ValueError("no (run, obstacle) pairs to draw")
    obstacles = sorted({p[1] for p in pairs})
    cols = min(3, len(obstacles))
    rows = -(-len(obstacles) // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.1 * cols + 0.4, 2.4 * rows + 1.0), sharex=True, sharey=True, squeeze=False
    )
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    groups = list(dict.fromkeys(p[0] for p in pairs))
    order = list(order) if order is not None else groups
    missing = [g for g in groups if g not in order]
    if missing:
        raise ValueError(f"order must name every group of pairs; it lacks {missing}")
    colours = {g: cycle[order.index(g) % len(cycle)] for g in groups}
    for ax, obstacle in zip(axes.flat, obstacles, strict=False):
        for group in groups:
            sel = [p for p in pairs if p[0] == group and p[1] == obstacle]
            if sel:
                ax.scatter(
                    [p[2] for p in sel], [100 * p[3] for p in sel], s=18, color=colours[group], label=group, alpha=0.85
                )
        ax.set_title(f"O{obstacle}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.set_ylim(-5, 105)
    for ax in axes.flat[len(obstacles) :]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("VAE depth error (m)", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("avoidance rate R_n (%)", fontsize=8)
    handles = [plt.Line2D([], [], ls="", marker="o", color=colours[g]) for g in groups]
    fig.legend(handles, groups, loc="lower center", ncol=min(4, len(groups)), fontsize=8, frameon=False)
    title = "depth quality vs avoidance per obstacle, train corridor: one point per run"
    if rho is not None:
        title += f" (Spearman over all: {rho:.2f})"
    fig.suptitle(title, fontsize=10)
    legend_rows = -(-len(groups) // 4)
    fig.tight_layout(rect=(0, 0.035 * legend_rows + 0.01, 1, 1))
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110))
    finally:
        plt.close(fig)


def flight_ends_figure(
    results: Mapping[str, Sequence],
    path: str | Path,
    *,
    layout=None,
    max_panels: int = 4,
) -> Path:
    """Where test flights ended, in the corridor's cross-section as the camera sees it (left is +y): one row
    per policy of ``results`` (``{name: [FlightRecord]}``), one panel per obstacle slot the flights stopped
    at (the ``max_panels`` slots where most flights of all policies ended), each flight a point coloured by
    what it hit: the obstacle of the slot, a wall/floor/ceiling, or (a cross) a side collision. ``layout``
    (a :class:`~torchrl_vaenav.sim.layouts.Layout`) draws the slot's obstacle behind the points; without it
    (drawn corridors flown without a layout seed) the points stand alone. Records written before end
    positions were kept (``end_y`` None) are skipped."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from torchrl_vaenav.sim.geometry import CORRIDOR_HEIGHT, HALF_WIDTH

    if max_panels < 1:
        raise ValueError(f"max_panels must be at least 1, got {max_panels}")
    ended = {name: [r for r in records if not r.success and r.end_y is not None] for name, records in results.items()}
    counts: dict[int, int] = {}
    for records in ended.values():
        for r in records:
            counts[r.obstacles_passed + 1] = counts.get(r.obstacles_passed + 1, 0) + 1
    if not counts:
        raise ValueError("no failed flight with an end position to draw")
    slots = sorted(sorted(counts, key=lambda s: -counts[s])[:max_panels])
    names = list(ended)
    fig, axes = plt.subplots(
        len(names), len(slots), figsize=(2.6 * len(slots) + 0.6, 3.0 * len(names) + 0.9), squeeze=False
    )
    for row, name in enumerate(names):
        for col, slot in enumerate(slots):
            ax = axes[row, col]
            obstacle = None
            if layout is not None and slot <= len(layout.obstacles):
                obstacle = layout.obstacles[slot - 1]
                for box in obstacle.boxes:
                    r = box.rect
                    ax.add_patch(Rectangle((r.y0, r.z0), r.y1 - r.y0, r.z1 - r.z0, color="0.8", zorder=0))
                if obstacle.sphere is not None:
                    s = obstacle.sphere
                    ax.add_patch(plt.Circle((s.y, s.z), s.radius, color="0.8", zorder=0))
            here = [r for r in ended[name] if r.obstacles_passed + 1 == slot]
            for label, colour, pick in (
                ("the obstacle", "tab:red", lambda r: r.collided_obstacle > 0 and not r.side_collision),
                ("wall, floor or ceiling", "tab:blue", lambda r: r.collided_obstacle == 0 and not r.side_collision),
                ("side collision", "black", lambda r: r.side_collision),
                ("step cap", "tab:green", lambda r: r.collided_obstacle < 0),
            ):
                sel = [r for r in here if pick(r)]
                if sel:
                    marker = "x" if label == "side collision" else "o"
                    ax.scatter(
                        [r.end_y for r in sel],
                        [r.end_z for r in sel],
                        s=14,
                        color=colour,
                        marker=marker,
                        alpha=0.7,
                        label=label,
                    )
            ax.set_xlim(HALF_WIDTH, -HALF_WIDTH)  # left (+y) on the left, as the camera sees it
            ax.set_ylim(0, CORRIDOR_HEIGHT)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            what = f"O{obstacle.id}" if obstacle is not None else "past the last obstacle"
            ax.set_title(f"slot {slot} ({what}): {len(here)} ended", fontsize=8)
            if col == 0:
                ax.set_ylabel("\n".join([*textwrap.wrap(name, 30)[:3], "z (m)"]), fontsize=7)
            if row == len(names) - 1:
                ax.set_xlabel("y (m), left to right", fontsize=7)
    handles, labels = [], []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.suptitle("where the failed test flights ended, by the slot they were flying at", fontsize=9)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110))
    finally:
        plt.close(fig)
