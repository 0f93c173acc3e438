"""Fly trained checkpoints (and the scripted reference policy) on a layout; write the paper's tables.

    python recipes/evaluate.py runs/paper__stm__0/best.pt runs/paper__single__0/best.pt --reference \
        --layout rearranged --flights 100 --out results/eval

Writes ``<out>/<layout>.md`` and ``<out>/<layout>.csv``: per obstacle, times avoided and avoidance rate;
then the finish share (flights that pass every obstacle), average distance and average avoidance rate
(Equation 2) with 95% intervals over flights, policies side by side, and the side collisions (Table 10).
``<out>/<layout>.records.json`` keeps every flight's record (for intervals over seeds: ``recipes/report.py``),
and ``<out>/<layout>.ends.png`` shows where the failed flights ended in the corridor's cross-section, beside
the obstacle they were flying at. Layouts: train,
rearranged, random (with --layout-seed), or an explicit order such as 7-5-8.

A set of corridors instead of one layout, named as a recipe's plan names them (ranges written ``random-<a>..<b>``):

    python recipes/evaluate.py runs/stm__0/best.pt runs/stm__1/best.pt --corridors random-3021..3070 \
        --flights 2 --out results/eval_wide

flies every policy on each corridor (each written as above, ``<out>/random-3021.md`` ...) and then writes
``<out>/corridors.md``: per policy the mean over the corridors (each counts once) of the finish share, distance
and Eq. 2, the corridors' lowest and highest finish share, and how many it finished no flight of.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from torchrl_vaenav.agent_io import load_agent
from torchrl_vaenav.checkpoint import write_text_atomic
from torchrl_vaenav.config import error_line
from torchrl_vaenav.evaluation import flight_summary_line, fly_policy, fly_reference, summarise
from torchrl_vaenav.evaluation.metrics import mean_over_corridors
from torchrl_vaenav.evaluation.plan import fly_corridor, policy_name, write_corridor
from torchrl_vaenav.plan_config import TEST_SEED, corridor_of, expand_corridors
from torchrl_vaenav.sim.layouts import DRAWN_LAYOUTS, parse_order


def _check(args) -> tuple:
    """The layout to fly and the loaded agents; ``ValueError`` naming the option and what is accepted."""
    if args.flights < 1:
        raise ValueError(f"--flights must be at least 1, got {args.flights}")
    for name in ("seed", "layout_seed"):
        value = getattr(args, name)
        if value is not None and value < 0:
            raise ValueError(f"--{name.replace('_', '-')} must be a non-negative integer, got {value}")
    if not args.checkpoints and not args.reference:
        raise ValueError("give at least one checkpoint or --reference")
    if args.corridors is not None:
        if args.layout is not None or args.layout_seed is not None:
            raise ValueError("--corridors names the corridors itself: give it or --layout / --layout-seed, not both")
        corridors = expand_corridors(args.corridors, name="--corridors")  # its errors name --corridors
        try:
            for stem in corridors:
                corridor_of(stem)
        except ValueError as err:
            raise ValueError(f"--corridors: {err}") from None
        if len(set(corridors)) != len(corridors):
            raise ValueError(f"--corridors names a corridor twice: {' '.join(args.corridors)}")
        return corridors, [(path, load_agent(path)) for path in args.checkpoints]
    args.layout = "train" if args.layout is None else args.layout
    try:
        layout = parse_order(args.layout)
    except ValueError as err:
        raise ValueError(f"--layout: {err}") from None
    if layout in DRAWN_LAYOUTS and args.layout_seed is None:
        raise ValueError(f"--layout {layout} needs --layout-seed (a fixed held-out corridor)")
    layout = args.layout if isinstance(layout, str) else list(layout)
    # every checkpoint is loaded (CheckpointError: missing, corrupt, foreign, invalid config) before any flight
    return layout, [(path, load_agent(path)) for path in args.checkpoints]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", nargs="*", type=Path, help="training checkpoints (latest.pt or best.pt)")
    parser.add_argument("--reference", action="store_true", help="add the scripted reference policy as a row")
    parser.add_argument(
        "--layout", default=None, help="train (the default), rearranged, random, shuffled or ids like 7-5-8"
    )
    parser.add_argument(
        "--layout-seed", type=int, default=None, help="for --layout random or shuffled: the corridor's seed"
    )
    parser.add_argument("--flights", type=int, default=100, help="test flights per policy")
    parser.add_argument(
        "--seed", type=int, default=TEST_SEED, help="seed of the first flight's start jitter (the test flights' seeds)"
    )
    parser.add_argument(
        "--corridors",
        nargs="+",
        default=None,
        help="instead of --layout: test corridors as a plan names them (train, rearranged, random-<N>, ranges such "
        "as random-3021..3070), each flown --flights times; their mean per policy in <out>/corridors.md",
    )
    parser.add_argument("--out", type=Path, default=Path("results/eval"))
    args = parser.parse_args(argv)
    try:
        layout, agents = _check(args)
    except ValueError as err:  # bad values and checkpoints (CheckpointError): one line, before any flight
        print(f"error: {error_line(err)}", file=sys.stderr)
        return 2
    seeds = list(range(args.seed, args.seed + args.flights))
    if args.corridors is not None:
        return _fly_corridors(layout, agents, seeds, args)
    stem = args.layout if args.layout_seed is None else f"{args.layout}-{args.layout_seed}"
    results = {}
    if args.reference:
        results["reference (scripted)"] = fly_reference(layout, seeds, layout_seed=args.layout_seed)
    for path, agent in agents:
        name = policy_name(agent, path)
        env = agent.make_env(seed=args.seed, layout=layout, layout_seed=args.layout_seed)
        results[name] = fly_policy(env, agent.actor, seeds, desc=name)
        env.close()
    print(write_corridor(results, args.out, stem))
    for name, records in results.items():
        print(flight_summary_line(summarise(records, len(records[0].layout)), title=name))
    print(f"wrote {args.out / stem}.md, .csv and .records.json (and .ends.png when a flight failed)")
    return 0


def _fly_corridors(corridors: list[str], agents: list, seeds: list[int], args) -> int:
    """Every policy on every corridor of ``--corridors``; each corridor written, then ``<out>/corridors.md``."""
    from tqdm.auto import tqdm

    by_policy: dict[str, list[dict]] = {}
    for stem in tqdm(corridors, desc="corridors", unit="corridor"):
        results = {}
        if args.reference:
            layout, layout_seed = corridor_of(stem)
            results["reference (scripted)"] = fly_reference(layout, seeds, progress=False, layout_seed=layout_seed)
        for path, agent in agents:
            results[policy_name(agent, path)] = fly_corridor(agent, stem, seeds, progress=False)
        write_corridor(results, args.out, stem)
        for name, records in results.items():
            by_policy.setdefault(name, []).append(summarise(records, len(records[0].layout)))
    table = corridors_table(by_policy, corridors, len(seeds))
    write_text_atomic(args.out / "corridors.md", table)
    print(table)
    for name, summaries in by_policy.items():
        print(
            flight_summary_line(mean_over_corridors(summaries), title=f"{name}, mean over {len(corridors)} corridors")
        )
    print(f"wrote {args.out}/<corridor>.md, .csv and .records.json for each corridor, and {args.out / 'corridors.md'}")
    return 0


def corridors_table(by_policy: dict[str, list[dict]], corridors: list[str], flights: int) -> str:
    """Markdown: per policy the mean over the corridors (each counts once) and the spread of their finish shares."""
    names = corridors if len(corridors) <= 4 else [corridors[0], "...", corridors[-1]]
    lines = [
        f"### {len(corridors)} corridors ({', '.join(names)}), {flights} flights each",
        "",
        "| policy | finish share | distance (m) | Eq. 2 | side collisions | lowest / highest finish | finished none |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, summaries in by_policy.items():
        mean = mean_over_corridors(summaries)
        shares = [s["success_rate"] for s in summaries]
        lines.append(
            f"| {name} | {100 * mean['success_rate']:.1f}% | {mean['average_distance_m']:.1f} | "
            f"{100 * mean['average_avoidance_rate']:.1f}% | {mean['side_collisions']} | "
            f"{100 * min(shares):.0f}% / {100 * max(shares):.0f}% | {sum(x == 0 for x in shares)} of {len(shares)} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
