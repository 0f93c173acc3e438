"""``python -m torchrl_vaenav.reliability {kill,soak,parallel} ...``: the reliability runs; JSON on stdout."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import time

from torchrl_vaenav import hardware


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m torchrl_vaenav.reliability", description=__doc__)
    sub = parser.add_subparsers(dest="what", required=True)
    kill = sub.add_parser("kill", help="kill -9 a training run repeatedly, resume it, check what survived")
    kill.add_argument("--trials", type=int, default=20)
    kill.add_argument("--frames", type=int, default=8000, help="the run's frame budget")
    kill.add_argument("--model", default="stm")
    kill.add_argument("--out", default="runs/reliability/kill")
    kill.add_argument("--no-compare", action="store_true", help="skip the uninterrupted reference runs")
    kill.add_argument(
        "--kill-window",
        type=float,
        nargs=2,
        default=(5.0, 15.0),
        metavar=("LO", "HI"),
        help="random kills land uniformly LO..HI seconds after a launch (widen it on a busy machine)",
    )
    kill.add_argument("--write-every", type=int, default=3, help="every n-th kill waits for a write (0: none)")
    kill.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="overrides",
        help="a recipes/train.py override for every run, e.g. --set replay_buffer.checkpoint=false (repeatable)",
    )
    kill.add_argument(
        "--write-timeout",
        type=float,
        default=600.0,
        help="seconds a kill waits for its write (the next checkpoint, or best.pt) before it gives up",
    )
    kill.add_argument(
        "--full",
        action="store_true",
        help="TrainConfig's defaults instead of the smoke preset, the wandb logger (offline) and the periodic "
        "evaluation on: write kills also land in best.pt writes",
    )
    soak = sub.add_parser("soak", help="memory over a long training run")
    soak.add_argument("--frames", type=int, default=100_000)
    soak.add_argument("--utd-ratio", type=float, default=0.1, help="TD3 updates per frame (0.1: 10,000 per 100k)")
    soak.add_argument("--model", default="stm")
    soak.add_argument("--capacity", type=int, default=5000)
    sub.add_parser("parallel", help="a ParallelEnv worker killed mid-run")
    args = parser.parse_args(argv)
    import torchrl  # noqa: F401  (torchrl sets its logger's level on import: import first, then quieten it)

    logging.getLogger("torchrl").setLevel(logging.WARNING)
    if args.what == "kill":
        from torchrl_vaenav.reliability.kill import run

        if args.trials < 1:
            parser.error(f"--trials must be at least 1, got {args.trials}")
        lo, hi = args.kill_window
        if not 0 < lo <= hi:
            parser.error(f"--kill-window needs 0 < LO <= HI, got {lo} {hi}")
        if args.write_timeout <= 0:
            parser.error(f"--write-timeout must be positive, got {args.write_timeout}")
        if args.write_every < 0:
            parser.error(f"--write-every must be at least 0, got {args.write_every}")
        report = run(
            args.out,
            trials=args.trials,
            total_frames=args.frames,
            model=args.model,
            compare=not args.no_compare,
            kill_window=(lo, hi),
            write_every=args.write_every,
            overrides=tuple(args.overrides),
            full=args.full,
            write_timeout=args.write_timeout,
            progress=lambda m: print(m, file=sys.stderr),
        )
        result = {**dataclasses.asdict(report), "data_lost": report.data_lost}
    elif args.what == "soak":
        from torchrl_vaenav.reliability.soak import run

        if args.utd_ratio <= 0:
            parser.error(f"--utd-ratio must be positive, got {args.utd_ratio}")
        try:
            report = run(frames=args.frames, model=args.model, utd_ratio=args.utd_ratio, capacity=args.capacity)
        except ValueError as err:
            parser.error(str(err))
        result = {**dataclasses.asdict(report), "growth": report.growth}
        result["samples"] = result["samples"][:: max(1, len(result["samples"]) // 50)]
    else:
        from torchrl_vaenav.reliability.parallel import killed_worker

        result = killed_worker()
    result = {"run": args.what, "date": time.strftime("%Y-%m-%d"), "hardware": hardware.describe(), **result}
    print(json.dumps(result, indent=2, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
