"""Compare VAEs by their depth error per obstacle, on the same held-out frames of each corridor.

    python recipes/vae_depth.py results/vae_spread/vae.pt results/vae_shuffled/vae.pt
    python recipes/vae_depth.py A.pt B.pt --layouts train rearranged --frames 600 --seed 123 --out table.md
    python recipes/vae_depth.py results/vae_near4/vae.pt --layouts train --mirror --depth-range 4
    python recipes/vae_depth.py recipes/vae/bothnear4.pt --layouts random-3001 random-3002 --depth-range 4

The frames come from noisy scripted flights (``collect_frames``: the views a pilot meets), rendered once per
corridor and shared by every VAE; the error is the mean absolute depth error (m) of the frames whose next
obstacle lies within 4 m, per obstacle, and over all of them (against the depth clipped at --depth-range, for a
VAE fitted to reconstruct that). With --mirror, each corridor's frames are scored a second time flipped left-right
(pixels and depth): the frames that ``optim.mirror`` encodes. Prints a Markdown table (and writes it to --out).
A training checkpoint holds its VAE too: pass ``runs/.../latest.pt`` to score the VAE a run trained.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from torchrl_vaenav import keys
from torchrl_vaenav.agent_io import CHECKPOINT_KIND
from torchrl_vaenav.checkpoint import CheckpointError, load_checkpoint, load_vae, vae_from_state, write_text_atomic
from torchrl_vaenav.evaluation.depth import depth_error_by_obstacle
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.plan_config import corridor_layout, corridor_of
from torchrl_vaenav.sim.layouts import DRAWN_LAYOUTS
from torchrl_vaenav.training import collect_frames


def _load(path: Path) -> ConvVAE:
    """The VAE of a ``vae.pt`` (``recipes/fit_vae.py``) or of a training checkpoint."""
    try:
        return load_vae(path)
    except CheckpointError as not_a_vae:
        try:
            data = load_checkpoint(path, kind=CHECKPOINT_KIND)
        except CheckpointError:
            raise not_a_vae from None
    if "vae" not in data:
        raise ValueError(f"the {data.get('model', '?')} checkpoint holds no VAE")
    return vae_from_state(data, "vae_hparams", "vae", source=path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("vaes", nargs="+", type=Path, help="vae.pt files or training checkpoints")
    parser.add_argument("--layouts", nargs="+", default=["train", "rearranged"], help="corridors to render")
    parser.add_argument("--frames", type=int, default=600, help="frames per corridor")
    parser.add_argument("--seed", type=int, default=123, help="seed of the scripted flights' noise")
    parser.add_argument("--out", type=Path, default=None, help="also write the table here (.md)")
    parser.add_argument("--mirror", action="store_true", help="also score the frames flipped left-right")
    parser.add_argument("--depth-range", type=float, default=None, help="score against the depth clipped at M m")
    args = parser.parse_args(argv)
    if args.frames < 1:
        parser.error(f"--frames must be at least 1, got {args.frames}")
    if args.depth_range is not None and not 0 < args.depth_range <= 10:
        parser.error(f"--depth-range must lie in (0, 10] m (the camera's far plane is 10 m), got {args.depth_range}")
    corridors = {}
    for stem in args.layouts:
        try:  # random / shuffled: a new corridor at every reset; random-3002: that one corridor
            corridors[stem] = (stem, None) if stem in DRAWN_LAYOUTS else corridor_of(stem)
        except ValueError as err:
            parser.error(f"--layouts: {err}")
    for path in args.vaes:
        if not path.is_file():
            parser.error(f"{path} is not a file")
    vaes = {}
    for path in args.vaes:
        try:
            vaes[str(path)] = _load(path).eval()
        except (CheckpointError, ValueError) as err:
            parser.error(f"{path}: {err}")
    lines = [
        f"Depth error (m) per obstacle, frames of noisy scripted flights whose next obstacle lies within 4 m "
        f"(`python recipes/vae_depth.py {' '.join(sys.argv[1:] if argv is None else argv)}`):",
        "",
        "| corridor | VAE | " + " | ".join(f"O{i}" for i in range(1, 10)) + " | all (frames) |",
        "|---|---|" + "---|" * 10,
    ]
    for stem, (spec, layout_seed) in corridors.items():
        layout = stem  # a fixed random corridor names its texture style (0: the train corridor's)
        if layout_seed is not None and spec == "random":
            layout += f" (texture {corridor_layout(stem).texture_style})"
        frames = collect_frames(args.frames, layout=spec, layout_seed=layout_seed, seed=args.seed, progress=False)
        views = [(layout, frames)]
        if args.mirror:
            flipped = frames.clone()
            flipped[keys.PIXELS], flipped[keys.DEPTH] = frames[keys.PIXELS].flip(-1), frames[keys.DEPTH].flip(-1)
            views.append((f"{layout}, mirrored", flipped))
        for label, view in views:
            for name, vae in vaes.items():
                with torch.no_grad():
                    errors = depth_error_by_obstacle(vae, view, depth_range=args.depth_range)
                cells = [f"{errors[i]['depth_error_m']:.2f}" if i in errors else "-" for i in range(1, 10)]
                count = sum(e["frames"] for e in errors.values())
                mean = sum(e["depth_error_m"] * e["frames"] for e in errors.values()) / max(count, 1)
                lines.append(f"| {label} | {name} | " + " | ".join(cells) + f" | {mean:.3f} ({count}) |")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out is not None:
        write_text_atomic(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
