"""Fly a trained checkpoint once and write the flight as a GIF, and an MP4 beside it with --mp4: the camera,
the VAE's depth and the true depth (colour bar in metres), a chase view and the track from above and aside.

python recipes/fly_video.py artifacts/stm_quick/agent.pt --out flight.gif --mp4 flight.mp4
python recipes/fly_video.py runs/paper__stm__0/best.pt --layout rearranged --seed 20000 --out flight.gif

--mp4 needs the video extra (pip install "torchrl_vaenav[video]": imageio and imageio-ffmpeg).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from torchrl_vaenav.agent_io import load_agent
from torchrl_vaenav.checkpoint import CheckpointError
from torchrl_vaenav.evaluation.video import check_mp4_writer, record_flight
from torchrl_vaenav.sim.layouts import DRAWN_LAYOUTS, parse_order


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=Path, help="a training checkpoint (latest.pt or best.pt)")
    parser.add_argument("--layout", default="train", help="train, rearranged, random, shuffled or ids like 7-5-8")
    parser.add_argument(
        "--layout-seed", type=int, default=None, help="for --layout random or shuffled: the corridor's seed"
    )
    parser.add_argument("--seed", type=int, default=20_000, help="the flight's start-jitter seed")
    parser.add_argument("--max-steps", type=int, default=None, help="stop after this many control steps")
    parser.add_argument("--out", type=Path, default=Path("flight.gif"), help="the GIF")
    parser.add_argument("--mp4", type=Path, default=None, help="also write the flight as this MP4")
    args = parser.parse_args(argv)
    if args.out.suffix.lower() != ".gif":
        parser.error(f"--out must end in .gif, got {args.out}")
    if args.mp4 is not None and args.mp4.suffix.lower() != ".mp4":
        parser.error(f"--mp4 must end in .mp4, got {args.mp4}")
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"--max-steps must be at least 1, got {args.max_steps}")
    try:
        layout = parse_order(args.layout)
    except ValueError as err:
        parser.error(str(err))
    if layout in DRAWN_LAYOUTS and args.layout_seed is None:
        parser.error(f"--layout {layout} needs --layout-seed")
    try:
        if args.mp4 is not None:
            check_mp4_writer()
        agent = load_agent(args.checkpoint)
    except (CheckpointError, ImportError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    layout = args.layout if isinstance(layout, str) else list(layout)
    result = record_flight(
        agent,
        args.out,
        mp4=args.mp4,
        layout=layout,
        seed=args.seed,
        layout_seed=args.layout_seed,
        max_steps=args.max_steps,
    )
    end = "reached the end" if result["success"] else f"hit obstacle {result['collided_obstacle']}"
    if not result["success"] and result["collided_obstacle"] == 0:
        end = "hit the corridor shell"
    if result["side_collision"]:
        end += " (side collision)"
    print(
        f"{result['frames']} frames, {result['distance']:.1f} m, {result['obstacles_passed']} obstacles passed, "
        f"{end}: wrote {args.out}{'' if args.mp4 is None else f' and {args.mp4}'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
