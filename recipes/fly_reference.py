"""Fly the scripted reference policy through the train and rearranged layouts; print the flight tables.

python recipes/fly_reference.py [--flights 100] [--layouts train rearranged] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

from torchrl_vaenav.evaluation import flight_table, fly_reference, summarise


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--flights", type=int, default=100, help="seeded flights per layout")
    parser.add_argument("--layouts", nargs="+", default=["train", "rearranged"], help="layouts to fly")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first flight")
    parser.add_argument("--width", type=int, default=178, help="camera width (pixels)")
    parser.add_argument("--height", type=int, default=72, help="camera height (pixels)")
    args = parser.parse_args(argv)
    if args.flights < 1:
        parser.error(f"--flights must be at least 1, got {args.flights}")
    failed = False
    for layout in args.layouts:
        t0 = time.perf_counter()
        seeds = range(args.seed, args.seed + args.flights)
        records = fly_reference(layout, seeds, width=args.width, height=args.height)
        print(flight_table(records, title=f"reference policy, {layout} layout"))
        s = summarise(records, len(records[0].layout))
        print(f"({time.perf_counter() - t0:.0f} s)\n")
        failed |= s["success_rate"] < 0.95
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
