"""Which obstacles stop a recipe's test flights, and which way the flights missed their passages, from the
committed flight records alone (no flying): one table summed over the runs and the corridors, then one row per
corridor (its texture style, its order and shifts, its finish share).

    python recipes/misses.py results/confirm/stm_allnearmir__* --eval eval_best --corridors 'random-100*'

Each run is a run folder or its collected copy under ``results/``; ``--eval`` names its records' folder (``eval``:
latest.pt's flights, ``eval_best``: best.pt's, ``check``: the plan's check corridors') and ``--corridors`` a glob
over the corridor names (``train``, ``rearranged``, ``random-1001``, ...). The sides:
:mod:`torchrl_vaenav.evaluation.misses`.
"""

from __future__ import annotations

import argparse
import fnmatch
import sys
from pathlib import Path

from torchrl_vaenav.evaluation.misses import corridor_table, miss_table, pooled_misses
from torchrl_vaenav.evaluation.records import records_from_json

SUFFIX = ".records.json"


def corridor_records(runs: list[Path], folder: str, pattern: str) -> list[tuple[str, list]]:
    """``(stem, records)`` of every corridor of ``runs`` whose name matches ``pattern``, one policy per file.

    Raises:
        FileNotFoundError: a run without the records folder, or no corridor matching ``pattern``.
        ValueError: a records file that holds more than one policy.
    """
    found = []
    for run in runs:
        where = run / folder
        if not where.is_dir():
            raise FileNotFoundError(
                f"{run} has no {folder}/ folder of flight records (accepted: eval, eval_best, check)"
            )
        for path in sorted(where.glob(f"*{SUFFIX}")):
            stem = path.name[: -len(SUFFIX)]
            if not fnmatch.fnmatchcase(stem, pattern):
                continue
            policies = records_from_json(path.read_text(), source=str(path))
            if len(policies) != 1:
                raise ValueError(f"{path} holds {len(policies)} policies; this table reads one run's flights")
            found.append((stem, next(iter(policies.values()))))
    if not found:
        raise FileNotFoundError(f"no corridor matching {pattern!r} in {folder}/ of {', '.join(map(str, runs))}")
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (or their collected copies)")
    parser.add_argument(
        "--eval",
        default="eval",
        help="the records' folder: eval (latest.pt), eval_best (best.pt) or check (the check corridors)",
    )
    parser.add_argument("--corridors", default="*", help="a glob over corridor names, e.g. 'random-*' or train")
    args = parser.parse_args(argv)
    try:
        corridors = corridor_records(args.runs, args.eval, args.corridors)
        table = miss_table(pooled_misses(corridors))
        rows = corridor_table(corridors)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    flights = sum(len(records) for _, records in corridors)
    print(f"{flights} flights on {len(corridors)} corridor(s) of {len(args.runs)} run(s), {args.eval}/{args.corridors}")
    print("\n".join(table))
    print()
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
