"""Training curves like the paper's Figures 10-13 from logged runs: per model, the mean over its seeds
and a min-max band of the average reward of every 20 flights and the average distance of the last 20.

    python recipes/plot_curves.py stm=runs/study/stm__0,runs/study/stm__1 single=runs/study/single__0 \
        --out results/curves.png

Each run is a run directory (its ``csv/scalars``) or a copy of its scalars under ``results/``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from torchrl_vaenav import hardware
from torchrl_vaenav.evaluation.figures import training_curves


def _hardware(run: Path) -> str:
    summary = run / "summary.json"
    info = json.loads(summary.read_text()).get("hardware") if summary.is_file() else None
    return hardware.label(info)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="+", help="LABEL=RUN[,RUN...] per model")
    parser.add_argument("--out", type=Path, default=Path("curves.png"))
    parser.add_argument("--title", default="")
    parser.add_argument("--smooth", type=int, default=5, help="running-mean width in grid points (1: none)")
    args = parser.parse_args(argv)
    groups = {}
    for item in args.models:
        label, sep, runs = item.partition("=")
        if not sep or not label or not runs:
            parser.error(f"expected LABEL=RUN[,RUN...], got {item!r}")
        groups[label] = [Path(r) for r in runs.split(",") if r]
    if args.smooth < 1:
        parser.error(f"--smooth must be at least 1, got {args.smooth}")
    machines = sorted({_hardware(r) for runs in groups.values() for r in runs})
    command = " ".join(["python recipes/plot_curves.py", *(argv if argv is not None else sys.argv[1:])])
    footnote = f"{command}  |  trained on: {'; '.join(machines)}"
    try:
        path = training_curves(groups, args.out, title=args.title, footnote=footnote, smooth=args.smooth)
    except (FileNotFoundError, KeyError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
