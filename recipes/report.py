"""A study's report: ``docs/results.md`` (or another page) and its figures, from a study folder alone.

    python recipes/report.py --collect runs/study           # copy the runs' small artifacts to results/study/
    python recipes/report.py                                # regenerate docs/results.md from results/study/
    python recipes/report.py --study results/confirm --out docs/confirm.md --img docs/img/confirm -d 0

``results/study/discussion.md`` (hand-written) is placed under the generated tables. ``--recipes`` (default
``results/confirm``, ``none`` to leave out) adds the recipes' bars: each run is held to the bars of its plan
(``config.json``; runs made before plans: the curated recipe they were). The page builders are
:mod:`torchrl_vaenav.evaluation.report`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from torchrl_vaenav.evaluation.report import write_report
from torchrl_vaenav.evaluation.study import collect_run


def _warn(line: str) -> None:
    print(f"warning: {line}", file=sys.stderr)


def _interrupted(run: Path) -> bool:
    """Whether ``run``'s summary says its training was stopped (SIGINT/SIGTERM) and not resumed to its end."""
    try:
        return json.loads((run / "summary.json").read_text()).get("interrupted") is True
    except (OSError, ValueError, AttributeError):
        return False  # unreadable: collect_run refuses it with its own warning


def collect(runs_dir: Path, study: Path, depth_frames: int) -> None:
    """Copy every finished run under ``runs_dir`` into ``study`` (with the depth error of its VAE on
    ``depth_frames`` scripted frames, when not 0); an unfinished, stopped or damaged run is named and skipped."""
    from torchrl_vaenav.training.vae_pretrain import collect_frames

    frames = collect_frames(depth_frames, layout="train", seed=123, progress=False) if depth_frames else None
    for run in sorted(p for p in runs_dir.iterdir() if p.is_dir()):
        if not (run / "summary.json").is_file() and ((run / "latest.pt").is_file() or (run / "config.json").is_file()):
            print(f"skipped {run}: its training has not finished (no summary.json)")
            continue
        if _interrupted(run):
            print(f"skipped {run}: its training was stopped before its end (the command that started it resumes it)")
            continue
        try:
            dest = collect_run(run, study / run.name, depth_frames=frames)
        except ValueError as err:  # a truncated summary.json or config.json: the rest of the study goes on
            _warn(f"skipped run {run.name} ({run}): {err}")
            continue
        print(f"collected {run} -> {dest}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--collect", type=Path, default=None, help="copy the runs under this folder first")
    parser.add_argument("--study", type=Path, default=Path("results/study"))
    parser.add_argument("--out", type=Path, default=Path("docs/results.md"))
    parser.add_argument("--img", type=Path, default=Path("docs/img"))
    parser.add_argument("--options", type=Path, default=Path("results/options"), help="stale-latent option runs")
    parser.add_argument("--title", default="Results", help="the page's title")
    parser.add_argument(
        "--recipes",
        default="results/confirm",
        help="the recipes' collected runs, whose bars the page adds ('none': leave them out; the study itself: "
        "the recipes' own page, with the retired recipes' history)",
    )
    parser.add_argument("-d", "--depth-frames", type=int, default=600, help="frames for the depth error (0: skip)")
    args = parser.parse_args(argv)
    if args.depth_frames < 0:
        parser.error(f"--depth-frames must be non-negative, got {args.depth_frames}")
    recipes = None if args.recipes == "none" else Path(args.recipes)
    if recipes is not None and not recipes.is_dir():
        parser.error(f"--recipes: {recipes} is not a folder (give the collected recipe runs, or 'none')")
    try:
        if args.collect is not None:
            if not args.collect.is_dir():
                parser.error(f"--collect: {args.collect} is not a folder")
            collect(args.collect, args.study, args.depth_frames)
        path = write_report(args.study, args.out, args.img, args.options, title=args.title, recipes=recipes, warn=_warn)
    except (FileNotFoundError, ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
