"""Fit the Conv-VAE alone on frames flown in the corridor; write depth figures and per-obstacle errors.

    python recipes/fit_vae.py [--frames 3000] [--updates 1500] [--out outputs/vae] ...
    python recipes/fit_vae.py --poses spread ...   # frames from poses over the whole corridor, no policy
    python recipes/fit_vae.py --layout random train ...   # frames split evenly over several layouts
    python recipes/fit_vae.py --depth-range 4 ...   # reconstruct the depth clipped at 4 m: a latent of what is near

The ``vae.pt`` it writes starts a training run with ``vae.init=<path>`` (``vae.train=false`` keeps it frozen).

Writes ``vae.pt`` (the trained VAE), ``depth_by_obstacle.png`` (RGB / true depth / predicted depth per
obstacle), ``depth_by_obstacle.md`` and ``losses.csv``, each atomically and durably (a kill leaves the old
file or the whole new one).
"""

from __future__ import annotations

import argparse
import csv
import functools
import io
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_vaenav.checkpoint import save_vae, write_text_atomic
from torchrl_vaenav.evaluation.depth import depth_error_by_obstacle, depth_figure
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.sim.layouts import parse_order
from torchrl_vaenav.training import collect_frames, collect_pose_frames, fit_vae


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=3000, help="frames to collect")
    parser.add_argument("--updates", type=int, default=1500, help="VAE updates")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--beta", type=float, default=1.0, help="weight of the KL term")
    parser.add_argument(
        "--layout",
        nargs="+",
        default=["train"],
        help="train, rearranged, random, shuffled or ids like 7-5-8; several split the frames evenly between them",
    )
    parser.add_argument("--action-noise", type=float, default=0.5, help="std of the noise on the scripted flights")
    parser.add_argument(
        "--poses",
        choices=("flights", "spread"),
        default="flights",
        help="flights: frames of noisy scripted flights; spread: camera poses drawn over the whole corridor",
    )
    parser.add_argument(
        "--depth-range",
        type=float,
        default=None,
        help="reconstruct the depth clipped at this range (m, at most the camera's 10 m far plane); default: all",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("outputs/vae"))
    args = parser.parse_args(argv)
    for name in ("frames", "updates", "batch_size"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if args.depth_range is not None and not 0 < args.depth_range <= 10.0:
        parser.error(f"--depth-range must lie in (0, 10] m (the camera's far plane), got {args.depth_range}")
    if args.batch_size > args.frames:
        parser.error(f"--batch-size {args.batch_size} exceeds --frames {args.frames}")
    for layout in args.layout:
        try:
            parse_order(layout)
        except ValueError as err:
            parser.error(f"--layout: {err}")
    if args.frames < len(args.layout):
        parser.error(f"--frames {args.frames} is fewer than the {len(args.layout)} layouts of --layout")
    args.out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(args.seed)
    t0 = time.perf_counter()
    if args.poses == "spread":
        collect = collect_pose_frames
    else:
        collect = functools.partial(collect_frames, action_noise=args.action_noise)
    # the held-out frames come from noisy scripted flights either way: the views a pilot meets
    test_collect = functools.partial(collect_frames, action_noise=args.action_noise)
    train = _split_over_layouts(collect, args.frames, args.layout, seed=args.seed)
    test = _split_over_layouts(test_collect, max(args.frames // 4, len(args.layout)), args.layout, seed=args.seed + 1)
    vae = ConvVAE()
    clip = {"depth_range": args.depth_range}
    before = depth_error_by_obstacle(vae, test, **clip)
    result = fit_vae(
        vae,
        train,
        updates=args.updates,
        batch_size=args.batch_size,
        lr=args.lr,
        beta=args.beta,
        seed=args.seed,
        **clip,
    )
    after = depth_error_by_obstacle(vae, test, **clip)
    save_vae(args.out / "vae.pt", vae)
    depth_figure(vae, test, args.out / "depth_by_obstacle.png", **clip)
    rows = [["update", "loss", "depth_error_m"]]
    rows += [[i, loss, err] for i, (loss, err) in enumerate(zip(result.losses, result.depth_errors_m, strict=True))]
    write_text_atomic(args.out / "losses.csv", _csv_text(rows))
    shown = {
        k: " ".join(v) if isinstance(v, list) else v for k, v in vars(args).items() if k != "out" and v is not None
    }
    options = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in shown.items())
    lines = [
        f"Depth error per obstacle on {sum(v['frames'] for v in after.values())} held-out frames "
        f"(next obstacle within 4 m), after {args.updates} updates on {args.frames} frames "
        f"(`python recipes/fit_vae.py {options}`):",
        "",
        "| obstacle | frames | depth error before (m) | depth error after (m) |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| O{o} | {after[o]['frames']} | {before[o]['depth_error_m']:.3f} | {after[o]['depth_error_m']:.3f} |"
        for o in sorted(after)
    ]
    table = "\n".join(lines) + "\n"
    write_text_atomic(args.out / "depth_by_obstacle.md", table)
    print(table)
    print(
        f"wrote {args.out}/vae.pt, depth_by_obstacle.png, depth_by_obstacle.md, losses.csv "
        f"({time.perf_counter() - t0:.0f} s)"
    )
    return 0


def _csv_text(rows: list[list]) -> str:
    text = io.StringIO(newline="")
    csv.writer(text).writerows(rows)
    return text.getvalue()


def _split_over_layouts(collect, frames: int, layouts: list[str], *, seed: int) -> TensorDict:
    """``frames`` frames from ``collect``, split as evenly as whole frames allow over ``layouts``, one after another."""
    counts = [frames // len(layouts) + (i < frames % len(layouts)) for i in range(len(layouts))]
    return torch.cat([collect(n, layout=layout, seed=seed) for n, layout in zip(counts, layouts, strict=True)])


if __name__ == "__main__":
    raise SystemExit(main())
