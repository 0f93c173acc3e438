"""Each obstacle of the train corridor from the UAV's camera (2 m before it, on the corridor's axis), its depth
(0 m to the far plane, with a colour bar in metres) and from outside the flight path (an oblique view from
behind and to the side): ``docs/img/obstacles.png``.

    python recipes/obstacle_gallery.py --out docs/img/obstacles.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torchrl_vaenav.checkpoint import atomic_write
from torchrl_vaenav.evaluation.depth_maps import depth_colorbar, show_depth
from torchrl_vaenav.sim import CorridorSim
from torchrl_vaenav.sim.geometry import CORRIDOR_HEIGHT


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("docs/img/obstacles.png"))
    parser.add_argument("--ahead", type=float, default=2.0, help="camera distance before each obstacle (m)")
    args = parser.parse_args(argv)
    if not 0.3 <= args.ahead <= 3.5:
        parser.error(f"--ahead must lie in [0.3, 3.5] m (obstacles are 4 m apart), got {args.ahead}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sim = CorridorSim(layout="train", seed=0)
    far = sim.config.far
    try:
        fig, axes = plt.subplots(
            9, 3, figsize=(10, 13.8), gridspec_kw={"width_ratios": [2.47, 2.47, 1.33]}, layout="constrained"
        )
        mid = 0.5 * CORRIDOR_HEIGHT
        for row, obstacle in enumerate(sim.layout.obstacles):
            x = obstacle.x
            rgb, depth = sim.render_camera((x - args.ahead, 0.0, mid))
            outside = sim.render_view((x - 3.0, -1.9, mid + 1.9), (x + 0.5, 0.3, mid - 0.6), size=(240, 180), fov=75)
            axes[row, 0].imshow(rgb)
            image = show_depth(axes[row, 1], depth, far=far)
            axes[row, 2].imshow(outside)
            titles = (
                f"O{obstacle.id} {obstacle.spec.name}: camera, {args.ahead:g} m before",
                "its depth (m)",
                "from behind and aside",
            )
            for ax, title in zip(axes[row], titles, strict=True):
                ax.set_title(title, fontsize=8)
                ax.axis("off")
        depth_colorbar(fig, image, list(axes[:, 1]), location="bottom", shrink=0.6, aspect=40)
        atomic_write(args.out, lambda tmp: fig.savefig(tmp, dpi=90))
        plt.close(fig)
    finally:
        sim.close()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
