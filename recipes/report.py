"""The reproduction study's report: ``docs/results.md`` and its figures, from ``results/study/`` alone.

    bash scripts/study.sh                                   # train and evaluate the runs (runs/study/)
    python recipes/report.py --collect runs/study           # copy their small artifacts to results/study/
    python recipes/report.py                                # regenerate docs/results.md from results/study/

``results/study/discussion.md`` (hand-written) is placed under the generated tables. ``--recipes`` (default
``results/confirm``, ``none`` to leave out) adds the whole-corridor bars of scripts/confirm.sh's collected runs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from torchrl_vaenav.checkpoint import write_text_atomic
from torchrl_vaenav.config import TrainConfig
from torchrl_vaenav.evaluation.figures import flight_ends_figure, training_curves
from torchrl_vaenav.evaluation.stats import seed_aggregate
from torchrl_vaenav.evaluation.study import (
    BEST,
    PAPER_REARRANGED_STM_RATE,
    PAPER_TRAIN,
    REFERENCE,
    budget,
    budget_label,
    budget_table,
    collect_run,
    depth_vs_avoidance,
    groups_of,
    load_study,
    minutes_label,
    obstacle_table,
    run_summary,
    side_table,
    summary_table,
)

COMMAND = "python recipes/report.py"
RECIPES_PAGE = Path("docs/confirm.md")  # the report of the recipe runs (--study results/confirm)
ORDER = ["reference", "stm", "continuous", "single", "mobilenet"]
# scripts/mobilenet.sh's budgets: the paper's 7,000 TD3 updates, and the default stm run's compute
MOBILENET_PAPER_BUDGET, MOBILENET_EQUAL_TIME = "mobilenet_paper_budget", "mobilenet_equal_time"
OPTION_FILES = ("config.json", "final_eval.json", "summary.json")


def _collect(runs_dir: Path, study: Path, depth_frames: int) -> None:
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


def _interrupted(run: Path) -> bool:
    """Whether ``run``'s summary says its training was stopped (SIGINT/SIGTERM) and not resumed to its end."""
    try:
        return json.loads((run / "summary.json").read_text()).get("interrupted") is True
    except (OSError, ValueError, AttributeError):
        return False  # unreadable: collect_run refuses it with its own warning


def _warn(line: str) -> None:
    print(f"warning: {line}", file=sys.stderr)


def _rate(groups, group, family):
    rows = [s for r in groups.get(group, []) if (s := run_summary(r, family)) is not None]
    if not rows:
        return None
    return (
        seed_aggregate([s["average_avoidance_rate"] for s in rows]),
        seed_aggregate([s["average_distance_m"] for s in rows]),
    )


def _bars(groups) -> list[str]:
    lines = ["## The bars", ""]
    stm = _rate(groups, "stm", "train")
    if stm:
        rate, dist = stm
        paper_d, paper_r = PAPER_TRAIN["stm"]
        lines.append(
            f"- stm on the train corridor: Eq. 2 IQM {100 * rate.iqm.point:.1f}% (bar {100 * paper_r:.1f}%: "
            f"{'met' if rate.iqm.point >= paper_r else f'missed by {100 * (paper_r - rate.iqm.point):.1f} points'}), "
            f"distance IQM {dist.iqm.point:.1f} m (bar {paper_d} m: "
            f"{'met' if dist.iqm.point >= paper_d else f'missed by {paper_d - dist.iqm.point:.1f} m'}), "
            f"{rate.seeds} seed(s)."
        )
    stm_r = _rate(groups, "stm", "rearranged")
    if stm_r:
        r = stm_r[0].iqm.point
        lines.append(
            f"- stm on the rearranged corridor: Eq. 2 IQM {100 * r:.1f}% (bar: more than "
            f"{100 * PAPER_REARRANGED_STM_RATE:.0f}%: {'met' if r > PAPER_REARRANGED_STM_RATE else 'missed'})."
            + _beside_randomised(groups, "rearranged")
        )
    models = ("stm", "continuous", "single", _mobilenet_group(groups))
    ranked = [(g, x[0].iqm.point) for g in models if (x := _rate(groups, g, "train"))]
    if len(ranked) > 1:
        ours = sorted(ranked, key=lambda gr: -gr[1])
        paper = [g for g, _ in ranked]
        holds = "holds" if [g for g, _ in ours] == paper else "does not hold"
        lines.append(
            f"- Ordering by Eq. 2 IQM on the train corridor: {' > '.join(f'{g} ({100 * v:.1f}%)' for g, v in ours)}"
            f"; the paper's order {' > '.join(paper)} {holds} among the models run."
            + _budget_caveat(groups, [g for g, _ in ranked])
        )
    equal = _rate(groups, MOBILENET_EQUAL_TIME, "train")
    if equal and stm:
        lines.append(
            f"- MobileNetV2 at the default stm run's compute ({MOBILENET_EQUAL_TIME}, "
            f"{budget_label(groups[MOBILENET_EQUAL_TIME][0])}): Eq. 2 IQM {100 * equal[0].iqm.point:.1f}% on the "
            f"train corridor against stm's {100 * stm[0].iqm.point:.1f}%, {equal[0].seeds} seed(s)."
        )
    missing = [g for g in ("stm", "continuous", "single", "mobilenet") if g not in groups]
    if len(missing) == 4 and len(lines) == 2:  # none of the paper's models (a screen): no bars to state
        return []
    if missing:
        lines.append(f"- Not in this study: {', '.join(missing)} (see the discussion).")
    rnd = _rate(groups, "stm_random", "random")
    if rnd:
        r = rnd[0].iqm.point
        lines.append(
            f"- stm trained on randomised corridors, on held-out random corridors: Eq. 2 IQM {100 * r:.1f}%, "
            f"{rnd[0].seeds} seed(s) (bar 80%: {'met' if r >= 0.8 else f'missed by {100 * (0.8 - r):.1f} points'})."
        )
    return [*lines, ""]


@dataclass(frozen=True)
class RecipeBar:
    """The whole-corridor bars of a recipe (scripts/confirm.sh), each an IQM over seeds of 100 test flights."""

    protocol: str
    train_rate: float  # Eq. 2 on the train corridor, at least
    train_distance: float  # m, at least
    rearranged_rate: float  # Eq. 2 on the rearranged corridor
    rearranged_strictly: bool  # "more than" (the paper protocol) rather than "at least"
    o9_passes: bool  # O9 passed in some train-corridor test flights
    randomised: bool = False  # trained with randomisation: held to RANDOM_BAR where flown on held-out random corridors
    best: bool = False  # held with best.pt (a recipe whose product is its selected checkpoint), not latest.pt


_BEST = RecipeBar("project's best recipe", 0.95, 32.0, 0.85, False, False)
_BEST_RANDOMISED = RecipeBar("project's best recipe", 0.95, 32.0, 0.85, False, False, randomised=True)
_PAPER = RecipeBar(
    "paper protocol", PAPER_TRAIN["stm"][1], PAPER_TRAIN["stm"][0], PAPER_REARRANGED_STM_RATE, True, True
)
_PAPER_SELECTED = replace(_PAPER, best=True)
RECIPE_BARS = {
    "stm_paper": _PAPER,
    # the paper protocol with a VAE that reconstructs the depth within 4 m (results/vae_near4)
    "stm_papernear": _PAPER,
    # papernear with the TD3 learning rates decaying to a tenth over the run
    "stm_papernearlr": _PAPER,
    # papernear with best.pt chosen on a periodic evaluation over the train corridor and shuffled corridors
    "stm_papernearsel": _PAPER_SELECTED,
    # papernearsel with exploration noise decaying from 0.4 to 0.1 over the run
    "stm_papernearexp": _PAPER_SELECTED,
    # papernearsel with exploration noise of 0.4 over the whole run
    "stm_papernearhi": _PAPER_SELECTED,
    # papernearsel with half of each TD3 batch mirrored (optim.mirror=0.5)
    "stm_papernearmir": _PAPER_SELECTED,
    # papernearsel with Ornstein-Uhlenbeck exploration noise of scale 0.3
    "stm_papernearou": _PAPER_SELECTED,
    "stm_best": _BEST,
    "stm_shuffled": _BEST_RANDOMISED,
    "stm_mixed": _BEST_RANDOMISED,
    # trained on a new random corridor per reset: also flown on the held-out random corridors
    "stm_random": _BEST_RANDOMISED,
    "stm_randomvae": _BEST_RANDOMISED,
    "stm_randommixed": _BEST_RANDOMISED,
    # the same two with the VAE fitted over random corridors and the train corridor (results/vae_both)
    "stm_randomboth": _BEST_RANDOMISED,
    "stm_randommixedboth": _BEST_RANDOMISED,
    # random, shuffled and train corridors, a third of the resets each, with results/vae_both
    "stm_all": _BEST_RANDOMISED,
    # all with a VAE over random corridors and the train corridor that reconstructs the depth within 4 m
    "stm_allnear": _BEST_RANDOMISED,
    # allnear with half of each TD3 batch mirrored (optim.mirror=0.5)
    "stm_allnearmir": _BEST_RANDOMISED,
    # all with the TD3 learning rates decaying to a tenth over the run
    "stm_alllr": _BEST_RANDOMISED,
}
# The two recipes the report sets side by side (issue: "paper protocol" and "the project's best recipe")
HEADLINE_RECIPES = (("paper protocol", "stm_papernearmir"), ("project's best recipe", "stm_allnear"))
# What each configuration key a recipe changes does, read against the paper (sections 3 and 4; TrainConfig's
# defaults are the paper's method). Sections (_BOOKKEEPING) and keys (_BOOKKEEPING_KEYS) that change how a run is
# logged, evaluated or computed, not what it learns, are not listed.
DEPARTURES = {
    "env.layout": "training corridors other than the paper's fixed train corridor",
    "env.start_spread": "a share of the training flights starts before a random obstacle slot, not at the start line",
    "env.train_share": "a share of the training resets on the train corridor",
    "env.shuffled_share": "a share of the training resets on the train corridor's obstacles in a new order",
    "env.finish": "the finish ends a flight as a truncation (the target bootstraps), the end wall out of the camera's "
    "range; the rewards are Table 3's",
    "vae.init": "the VAE is fitted before RL and loaded from this file (recipes/fit_vae.py: frames rendered from poses "
    "spread over corridors, no policy)",
    "vae.train": "the VAE is frozen during RL (the paper trains it alongside the agent)",
    "optim.n_steps": "n-step TD targets (the paper: 1-step)",
    "optim.mirror": "a share of each TD3 batch is the mirror image of its transitions about the corridor's centre "
    "plane (frames flipped, lateral IMU values and vy negated)",
    "optim.lr_final_scale": "the TD3 learning rates decay linearly over the run",
    "eval.layouts": "best.pt is chosen on a periodic evaluation over these corridors (seeds 10000+, never the test "
    "seeds); it changes no training",
    "collector.exploration": "the exploration noise's kind",
    "collector.exploration_scale": "the exploration noise's scale",
    "collector.exploration_final_scale": "the exploration noise decays to this scale over the run",
}
UNKNOWN = "not an option of this checkout's TrainConfig (the run was made by another version)"
_BOOKKEEPING = {"logger", "output_dir", "resume", "progress", "device", "seed", "checkpoint_every"}
_BOOKKEEPING_KEYS = {
    "eval.final_flights",  # the study's own 100 test flights replace the run's final evaluation
    "optim.compile",  # the same losses compiled (CompiledTD3Loss): same arithmetic
    "collector.num_workers",  # how collection is spread over processes
    "collector.encode",  # where the VAE encodes (main process or worker)
}
ORDER_MODELS = ("stm", "continuous", "single")  # the paper's order, best first
RANDOM_BAR = 0.80  # Eq. 2 on held-out random corridors, trained with randomisation (stm_random)
SEEDS_ASKED = 3


def _verdict(value: float, bar: float, *, strictly: bool = False, unit: str = "%") -> str:
    scale = 100 if unit == "%" else 1
    met = value > bar if strictly else value >= bar
    return "met" if met else f"missed by {scale * (bar - value):.1f}{' points' if unit == '%' else ' m'}"


def _recipe_line(groups, group: str, bar: RecipeBar, label: str) -> str | None:
    """The bars of one recipe group, over the runs ``groups[group]`` holds; ``None`` when none was flown."""
    prefix = BEST if bar.best else ""
    train, rearranged = _rate(groups, group, prefix + "train"), _rate(groups, group, prefix + "rearranged")
    if not train and not rearranged:
        return None
    parts = []
    if train:
        rate, dist = train
        parts.append(
            f"train corridor Eq. 2 IQM {100 * rate.iqm.point:.1f}% (bar {100 * bar.train_rate:.1f}%: "
            f"{_verdict(rate.iqm.point, bar.train_rate)}), distance IQM {dist.iqm.point:.1f} m (bar "
            f"{bar.train_distance} m: {_verdict(dist.iqm.point, bar.train_distance, unit='m')})"
        )
        if bar.o9_passes:
            rows = [s for r in groups[group] if (s := run_summary(r, prefix + "train")) and "times_avoided" in s]
            passes, flights = sum(s["times_avoided"][-1] for s in rows), sum(s["flights"] for s in rows)
            met = "met" if passes else "missed"
            parts.append(f"O9 passed in {passes} of {flights} test flights (bar: some: {met})")
    if rearranged:
        r, strictly = rearranged[0].iqm.point, bar.rearranged_strictly
        parts.append(
            f"rearranged corridor Eq. 2 IQM {100 * r:.1f}% (bar {'more than' if strictly else 'at least'} "
            f"{100 * bar.rearranged_rate:.0f}%: {_verdict(r, bar.rearranged_rate, strictly=strictly)})"
        )
    held_out = _rate(groups, group, prefix + "random") if bar.randomised else None
    if held_out:
        r, d, n = held_out[0].iqm.point, held_out[1].iqm.point, held_out[0].seeds
        few = "" if n >= SEEDS_ASKED else f", the bar asks for {SEEDS_ASKED}"
        parts.append(
            f"held-out random corridors Eq. 2 IQM {100 * r:.1f}% over {n} seed(s){few} (bar "
            f"{100 * RANDOM_BAR:.0f}%, trained with randomisation: {_verdict(r, RANDOM_BAR)}), distance IQM "
            f"{d:.1f} m"
        )
    seeds = max(x[0].seeds for x in (train, rearranged) if x)
    asked = "" if seeds >= SEEDS_ASKED else f"; the bars ask for {SEEDS_ASKED}"
    held = ", held with best.pt" if bar.best else ""
    return f"- {group}{label} (bars of the {bar.protocol}{held}), {seeds} seed(s){asked}: {'; '.join(parts)}."


def _recipe_bars(groups) -> list[str]:
    """The whole-corridor bars section (:func:`_recipe_bar_lines`) and the two headline recipes side by side; empty
    where ``groups`` holds no recipe run."""
    lines = _recipe_bar_lines(groups)
    return ["## The whole-corridor bars", "", *lines, "", *_side_by_side(groups)] if lines else []


def _recipe_bar_lines(groups) -> list[str]:
    """One line per recipe group of ``RECIPE_BARS`` with its bars, met or missed by how much. A group with more
    seeds than the bars ask for gets a second line over its first ``SEEDS_ASKED`` seeds (the lowest numbers), so
    that the bars' own count is always reported beside the IQM over every seed."""
    lines = []
    for group, bar in RECIPE_BARS.items():
        if group == "stm_random" and "stm" in groups:  # a study's stm_random: held to its bar in _bars
            continue
        line = _recipe_line(groups, group, bar, "")
        if line is None:
            continue
        lines.append(line)
        runs = sorted(groups[group], key=lambda r: r.seed if r.seed is not None else -1)
        if len(runs) > SEEDS_ASKED:
            first = runs[:SEEDS_ASKED]
            label = f", seeds {', '.join(str(r.seed) for r in first)} of {len(runs)} (the bars' {SEEDS_ASKED})"
            lines.append(_recipe_line({group: first}, group, bar, label))
    return lines + _recipe_orderings(groups)


def _config_departures(run) -> list[tuple[str, object, str]]:
    """``(key, value, what it does)`` for each training option of ``run`` that differs from ``TrainConfig``'s
    defaults (the paper's method), bookkeeping left out; an option this checkout's ``TrainConfig`` lacks (a run
    made by another version) is listed as ``UNKNOWN``."""
    defaults = asdict(TrainConfig())
    config = json.loads((run.path / "config.json").read_text())
    out = []
    for section, values in config.items():
        if section in _BOOKKEEPING or not isinstance(values, dict):
            continue
        for key, value in values.items():
            name = f"{section}.{key}"
            if name in _BOOKKEEPING_KEYS:
                continue
            if key not in defaults.get(section, {}):
                out.append((name, value, UNKNOWN))
            elif defaults[section][key] != value:
                default = json.dumps(defaults[section][key])
                out.append((name, value, DEPARTURES.get(name, f"changed from TrainConfig's default, {default}")))
    return out


_SIDE_FAMILIES = (
    ("train", "train corridor"),
    ("rearranged", "rearranged corridor"),
    ("random", "held-out random corridors"),
)


def _side_by_side(groups) -> list[str]:
    """The paper-protocol and best recipes of ``HEADLINE_RECIPES`` in one table beside the paper's figures, each
    with the options it changes from the paper's method and what each does."""
    present = [(label, g) for label, g in HEADLINE_RECIPES if g in groups]
    if not present:
        return []
    header = "| | the paper (stm) | " + " | ".join(f"{label}: `{g}`" for label, g in present) + " |"
    rows = {
        "checkpoint": ["-"],
        "seeds": ["-"],
        "train corridor: Eq. 2 IQM [95% CI]": [f"{100 * PAPER_TRAIN['stm'][1]:.1f}%"],
        "train corridor: distance IQM": [f"{PAPER_TRAIN['stm'][0]} m"],
        "train corridor: flights that pass O9": ["-"],
        "rearranged corridor: Eq. 2 IQM [95% CI]": [f"about {100 * PAPER_REARRANGED_STM_RATE:.0f}%"],
        "rearranged corridor: distance IQM": ["-"],
        "held-out random corridors: Eq. 2 IQM [95% CI]": ["-"],
        "held-out random corridors: distance IQM": ["-"],
    }
    notes = []
    for label, group in present:
        bar = RECIPE_BARS[group]
        prefix = BEST if bar.best else ""
        rows["checkpoint"].append("best.pt" if bar.best else "latest.pt")
        rows["seeds"].append(str(len(groups[group])))
        for family, name in _SIDE_FAMILIES:
            x = _rate(groups, group, prefix + family)
            rows[f"{name}: Eq. 2 IQM [95% CI]"].append(x[0].iqm.format(100, unit="%") if x else "not flown")
            rows[f"{name}: distance IQM"].append(f"{x[1].iqm.point:.1f} m" if x else "not flown")
        flown = [s for r in groups[group] if (s := run_summary(r, prefix + "train")) and "times_avoided" in s]
        passes, flights = sum(s["times_avoided"][-1] for s in flown), sum(s["flights"] for s in flown)
        rows["train corridor: flights that pass O9"].append(f"{passes} of {flights}")
        first = sorted(groups[group], key=lambda r: r.seed if r.seed is not None else -1)[0]
        changes = [f"    - `{key}={json.dumps(value)}`: {what}" for key, value, what in _config_departures(first)]
        source = f"seed {first.seed}'s config.json against TrainConfig's defaults"
        notes += [f"- {label}, `{group}` ({source}):" + ("" if changes else " none"), *changes]
    return [
        "## The two recipes side by side",
        "",
        "The paper protocol keeps the paper's start line, fixed train corridor and Table 3 reward; the project's "
        "best recipe departs from them where that flies better. Each lists below what it changes from the paper's "
        "method (TrainConfig's defaults). IQM over seeds of 100 test flights per corridor, 95% bootstrap interval "
        "over seeds.",
        "",
        header,
        "|---" * (2 + len(present)) + "|",
        *(f"| {name} | " + " | ".join(cells) + " |" for name, cells in rows.items()),
        "",
        *notes,
        "",
    ]


def _recipe_orderings(groups) -> list[str]:
    """The paper's ordering stm > continuous > single, per recipe that more than one of those models was run with."""
    recipes = sorted({g.split("_", 1)[1] for g in groups if "_" in g and g.split("_", 1)[0] in ORDER_MODELS})
    lines = []
    for recipe in recipes:
        ranked = [(m, x) for m in ORDER_MODELS if (x := _rate(groups, f"{m}_{recipe}", "train"))]
        if len(ranked) < 2:
            continue
        ours = sorted(ranked, key=lambda mx: -mx[1][0].iqm.point)
        holds = "holds" if [m for m, _ in ours] == [m for m, _ in ranked] else "does not hold"
        seeds = min(x[0].seeds for _, x in ranked)
        asked = "" if seeds >= SEEDS_ASKED else f" (the bar asks for {SEEDS_ASKED} seeds each)"
        cells = [f"{m} ({100 * x[0].iqm.point:.1f}%, {x[1].iqm.point:.1f} m, {x[0].seeds} seed(s))" for m, x in ours]
        lines.append(
            f"- Ordering under the {recipe} recipe, Eq. 2 IQM on the train corridor: {' > '.join(cells)}"
            + f"; the paper's order {' > '.join(m for m, _ in ranked)} {holds}{asked}."
        )
    return lines


def _mobilenet_group(groups) -> str:
    """The MobileNetV2 runs the ordering ranks: those at the paper's 7,000 updates where the study has them."""
    return MOBILENET_PAPER_BUDGET if MOBILENET_PAPER_BUDGET in groups else "mobilenet"


def _beside_randomised(groups, family: str) -> str:
    """What stm trained on randomised corridors reaches on ``family``, to set beside a fixed-corridor bar."""
    rnd = _rate(groups, "stm_random", family)
    if not rnd:
        return ""
    rate, dist = rnd
    return (
        f" stm trained on randomised corridors (stm_random, {rate.seeds} seed(s)) reaches Eq. 2 IQM "
        f"{100 * rate.iqm.point:.1f}% there, distance IQM {dist.iqm.point:.1f} m."
    )


def _budget_caveat(groups, ranked: list[str]) -> str:
    """A sentence naming the ranked models trained at a budget other than the first one's (stm's)."""
    samples = {g: {(b["td3_updates"], b["batch_size"]) for b in map(budget, groups[g])} for g in ranked}
    first = ranked[0]
    other = [g for g in ranked[1:] if samples[g] != samples[first]]
    if not other:
        return ""
    parts = [f"{g}: {budget_label(groups[g][0])}" for g in other]
    return (
        f" Budgets differ ({first}: {budget_label(groups[first][0])}; {'; '.join(parts)}), "
        "so that part of the order compares budgets as much as models (see Budgets)."
    )


def _option_row(run: Path) -> str:
    """One row of the options table; ``ValueError`` naming the file that is missing, truncated or damaged."""
    data = {}
    for name in OPTION_FILES:
        try:
            data[name] = json.loads((run / name).read_text())
        except (OSError, ValueError) as err:
            raise ValueError(f"{name} is missing, truncated or damaged ({err})") from None
    cfg, final, summary = (data[name] for name in OPTION_FILES)
    try:
        v, col = cfg["vae"], cfg["collector"]
        return (
            f"| {run.name} | {v['warmup_updates']} | {v['freeze_after'] or '-'} | {v['refresh_every'] or '-'} "
            f"| {col['exploration']} {col['exploration_scale']} | {cfg['collector']['total_frames']} "
            f"| {final['average_distance_m']:.1f} | {100 * final['average_avoidance_rate']:.1f}% | {final['flights']} "
            f"| {summary['counters']['vae_updates']} | {summary['timing']['refresh']:.1f} |"
        )
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{', '.join(OPTION_FILES)} lack a field the table needs ({err!r})") from None


def _options_table(options: Path) -> list[str]:
    """The stale-latent and exploration options on stm (results/options/*: 8,000-frame runs, one seed)."""
    rows = []
    for run in sorted(p for p in options.iterdir() if (p / "final_eval.json").is_file()):
        try:
            rows.append(_option_row(run))
        except ValueError as err:
            _warn(f"skipped option run {run.name}: {err}")
    if not rows:
        return []
    return [
        "## Stale latents and exploration (stm, one seed, 8,000 frames)",
        "",
        "From `results/options/` (the commands are in docs/training.md). Too short and too few seeds to rank the "
        "stale-latent options; the exploration noise is the one lever that separated here (at the full budget, "
        "three seeds, it did not: stm_ou in the tables above).",
        "",
        "| run | VAE warm-up updates | freeze after | refresh every | exploration | frames | distance (m) "
        "| Eq. 2 | flights | VAE updates | refresh time (s) |",
        "|---" * 11 + "|",
        *rows,
        "",
    ]


def _recipes_section(recipes: Path, out: Path) -> list[str]:
    """The whole-corridor bars of the recipe runs under ``recipes`` (scripts/confirm.sh, reported in full on
    ``RECIPES_PAGE``), for a study page whose own runs train with TrainConfig's defaults."""
    runs = load_study(recipes, on_skip=_warn)
    if not runs:
        raise FileNotFoundError(f"--recipes: {recipes} holds no runs; collect scripts/confirm.sh's runs first")
    groups = groups_of(runs)
    bars = _recipe_bar_lines(groups)
    if not bars:
        return []
    page = os.path.relpath(RECIPES_PAGE, out.parent)
    return [
        "## The whole-corridor recipes",
        "",
        "The runs above train with `TrainConfig`'s defaults, the paper's method as its sections 3 and 4 specify it. "
        f'The recipes of `scripts/confirm.sh` (docs/training.md, "Whole-corridor levers") are reported in full in '
        f"[{RECIPES_PAGE.name}]({page}), from `{recipes}/`; their bars, each an IQM over seeds of 100 test flights "
        "per corridor:",
        "",
        *bars,
        "",
        *_side_by_side(groups),
    ]


def write_report(
    study: Path,
    out: Path,
    img: Path,
    options: Path | None = None,
    *,
    title: str = "Results",
    recipes: Path | None = None,
) -> Path:
    """The study's page at ``out``; ``recipes``, a second study folder of scripts/confirm.sh's runs, adds their
    whole-corridor bars (skipped where it is ``study`` itself, whose own bars the page already gives)."""
    runs = load_study(study, on_skip=_warn)
    if not runs:
        raise FileNotFoundError(f"{study} holds no runs; run scripts/study.sh and --collect first")
    groups = groups_of(runs)
    groups = {g: groups[g] for g in sorted(groups, key=lambda g: (ORDER.index(g) if g in ORDER else 99, g))}
    trained = {g: rs for g, rs in groups.items() if g != REFERENCE}
    rel = Path(os.path.relpath(img, out.parent))  # the figures' folder, as the page links it
    lines = [
        f"# {title}",
        "",
        f"Generated by `{COMMAND}` from `{study}/` on {time.strftime('%Y-%m-%d')}; the runs were made by "
        "`recipes/train.py` (most through `bash scripts/study.sh`; each run's full configuration is its "
        "`config.json`) and collected with `python recipes/report.py --collect runs/study`. "
        "Every evaluation: 100 deterministic test flights per corridor, start jitter seeds 20000-20099 "
        "(`python recipes/evaluate.py RUN/latest.pt --layout L --flights 100`). Intervals: 95% stratified "
        "bootstrap over seeds (rliable); IQM = interquartile mean. A model with one seed shows its interval over "
        "the flights instead (marked). Held-out random corridors: the mean over the corridors evaluated.",
        "",
        "Runs and the hardware that trained them:",
        "",
        "| run | model | frames | TD3 updates x batch | training time (wall clock; the machine was shared with "
        "other work) | VAE updates skipped (non-finite) | hardware |",
        "|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        if run.group == REFERENCE:
            continue
        b = budget(run)
        minutes = minutes_label(b["minutes"]) + (" min" if b["minutes"] is not None else "")
        lines.append(
            f"| {run.name} | {run.model} | {b['frames'] or '?'} | {b['td3_updates'] or '?'} x {b['batch_size'] or '?'} "
            f"| {minutes} | {run.summary.get('counters', {}).get('vae_skipped', 'not counted')} "
            f"| {run.hardware} |"
        )
    lines += [""]
    lines += _bars(groups)
    lines += _recipe_bars(groups)
    if recipes is not None and recipes.resolve() != study.resolve():
        lines += _recipes_section(recipes, out)
    families = [
        ("train", "Train corridor (Tables 5-8)"),
        ("rearranged", "Rearranged corridor 7-5-8-9-2-1-6-4-3 (Table 9)"),
        ("random", "Held-out random corridors (beyond the paper)"),
    ]
    for family, title in families:
        table = summary_table(groups, family)
        if len(table) <= 2:
            continue
        lines += [f"## {title}", "", *table, ""]
        per_obstacle = obstacle_table(groups, family)
        if per_obstacle:
            lines += ["Per obstacle, in flight order: times avoided of 100 flights (rate R_n), mean over seeds.", ""]
            lines += [*per_obstacle, ""]
    best = [(f, t) for f, t in families if len(summary_table(groups, BEST + f)) > 2]
    if best:
        lines += [
            "## Checkpoint selection: best.pt beside latest.pt",
            "",
            "Each run's `best.pt` is the checkpoint with the highest Eq. 2 on its periodic evaluation (10 flights, "
            "start seeds 10000+, never the test seeds); `latest.pt` is where training ended. Both are flown on the "
            "same 100 test flights (`python recipes/evaluate.py RUN/best.pt ...`; `STUDY_BEST_LAYOUTS` in "
            "scripts/study.sh, which copies latest.pt's flights where `best.pt` holds the same pilot: equal actor "
            "and VAE weights, so the same deterministic flights). The tables above score `latest.pt`.",
            "",
        ]
        for family, title in best:
            lines += [f"### {title}: best.pt", "", *summary_table(groups, BEST + family), ""]
    budgets = budget_table(trained, "train")
    if len(budgets) > 2:
        lines += [
            "## Budgets: VAE + TD3 against MobileNetV2 + TD3 (section 4.5)",
            "",
            "What each model group was trained with, beside what it reached on the train corridor: compare rows at "
            "equal TD3 updates x batch (equal optimisation budget) or at equal training time (equal compute).",
            "",
            *budgets,
            "",
        ]
    lines += [
        "## Side collisions (Table 10)",
        "",
        "Flights of 100 that ended hitting an obstacle with no obstacle pixel nearer than 1 m in the camera frame "
        "(section 4.7), and all collisions, mean over seeds (random: over corridors too).",
        "",
        *side_table(groups, [f for f, _ in families]),
        "",
    ]
    if trained:
        machines = "; ".join(sorted({r.hardware for rs in trained.values() for r in rs}))
        curves = training_curves(
            {g: [r.path for r in rs] for g, rs in trained.items()},
            img / "results_curves.png",
            title="Training curves (Figures 10-13): mean over seeds, band = min..max",
            footnote=f"{COMMAND}  |  trained on: {machines}",
        )
        lines += ["## Training curves (Figures 10-13)", "", f"![training curves]({rel / curves.name})", ""]
        lines += [f"`{COMMAND}` from the logged scalars (`results/study/*/scalars`).", ""]
    lines += _ends_section(trained, img, rel)
    table, rho = depth_vs_avoidance(trained, img / "results_depth_vs_avoidance.png")
    if table:
        lines += ["## Depth quality against avoidance, per obstacle", ""]
        lines += [
            "Depth error: mean absolute error (m) of each run's final VAE on 600 noisy scripted frames of the train "
            "corridor within 4 m of the obstacle (`collect_frames(600, seed=123)`); R_n from the same run's train "
            f"evaluation, for the obstacles that at least one test flight reached. Spearman's rank correlation over "
            f"(run, obstacle) pairs: {'n/a' if rho is None else f'{rho:.2f}'} (negative: worse depth, more hits). "
            "Causality runs both ways: an obstacle that training flights rarely reached is also one the VAE "
            "saw little of.",
            "",
            *table,
            "",
            f"![depth vs avoidance]({rel / 'results_depth_vs_avoidance.png'})",
            "",
        ]
    if options is not None and options.is_dir():
        lines += _options_table(options)
    discussion = study / "discussion.md"
    if discussion.is_file():
        lines += [discussion.read_text().strip(), ""]
    return write_text_atomic(out, "\n".join(lines))


def _ends_section(trained: dict, img: Path, rel: Path) -> list[str]:
    """Per group, where its runs' failed test flights on the train corridor ended (records that keep end
    positions only; older ones are left out)."""
    from torchrl_vaenav.sim.layouts import make_layout

    figures = []
    for group, runs in trained.items():
        results = {
            run.name: run.evals["train"]
            for run in runs
            if any(r.end_y is not None and not r.success for r in run.evals.get("train", []))
        }
        if results:
            path = flight_ends_figure(results, img / f"ends_{group}.png", layout=make_layout("train"))
            figures += [f"![where {group}'s failed flights ended]({rel / path.name})", ""]
    if not figures:
        return []
    return [
        "## Where the failed flights end (train corridor)",
        "",
        "Each failed test flight of `latest.pt` at its last position in the corridor's cross-section, on the "
        'panel of the obstacle it was flying at, coloured by what it hit (docs/evaluation.md, "Where the failed '
        'flights end"); one row per run. Runs evaluated before records kept end positions are not drawn.',
        "",
        *figures,
    ]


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
        help="scripts/confirm.sh's collected runs, whose bars the page adds ('none': leave them out)",
    )
    parser.add_argument("-d", "--depth-frames", type=int, default=600, help="frames for the depth error (0: skip)")
    args = parser.parse_args(argv)
    if args.depth_frames < 0:
        parser.error(f"--depth-frames must be non-negative, got {args.depth_frames}")
    recipes = None if args.recipes == "none" else Path(args.recipes)
    if recipes is not None and not recipes.is_dir():
        parser.error(f"--recipes: {recipes} is not a folder (give the collected confirm runs, or 'none')")
    try:
        if args.collect is not None:
            if not args.collect.is_dir():
                parser.error(f"--collect: {args.collect} is not a folder")
            _collect(args.collect, args.study, args.depth_frames)
        path = write_report(args.study, args.out, args.img, args.options, title=args.title, recipes=recipes)
    except (FileNotFoundError, ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
