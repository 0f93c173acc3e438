"""A study's page (``docs/results.md``, ``docs/confirm.md``) and its figures, from a study folder alone.

:func:`write_report` reads the run folders :func:`~torchrl_vaenav.evaluation.study.collect_run` copied (one
``<group>__<seed>`` folder per run) and writes the page: the runs and their machines, the paper's bars (stm against
Table 5), the recipes' bars (:mod:`~torchrl_vaenav.evaluation.report_bars`: each run held to its plan), the tables
per corridor family, best.pt beside latest.pt, the budgets, side collisions, training curves, where the failed
flights end and the depth error against avoidance. Every table and line gives the finish share (flights that pass
every obstacle) beside Equation 2 and the distance.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path

from torchrl_vaenav.checkpoint import write_text_atomic
from torchrl_vaenav.evaluation import report_bars as rb
from torchrl_vaenav.evaluation.figures import flight_ends_figure, training_curves
from torchrl_vaenav.evaluation.study import (
    BEST,
    PAPER_REARRANGED_STM_RATE,
    PAPER_TRAIN,
    REFERENCE,
    budget,
    budget_label,
    budget_table,
    depth_vs_avoidance,
    groups_of,
    load_study,
    minutes_label,
    obstacle_table,
    side_table,
    summary_table,
)

COMMAND = "python recipes/report.py"
RECIPES_PAGE = Path("docs/confirm.md")  # the report of the recipe runs (--study results/confirm)
ORDER = ["reference", "stm", "continuous", "single", "mobilenet"]
# the MobileNetV2 budgets: the paper's 7,000 TD3 updates, and the default stm run's compute
MOBILENET_PAPER_BUDGET, MOBILENET_EQUAL_TIME = "mobilenet_paper_budget", "mobilenet_equal_time"
OPTION_FILES = ("config.json", "final_eval.json", "summary.json")
FAMILIES = (
    ("train", "Train corridor (Tables 5-8)"),
    ("rearranged", "Rearranged corridor 7-5-8-9-2-1-6-4-3 (Table 9)"),
    ("random", "Held-out random corridors (beyond the paper)"),
)


def _warn_default(line: str) -> None:
    import sys

    print(f"warning: {line}", file=sys.stderr)


def _figures(groups, group, family):
    return rb.figures(groups.get(group, []), family)


def _paper_verdict(value: float, bar: float, metric: str, *, strictly: bool = False) -> str:
    return ("met" if value > bar else "missed") if strictly else rb.verdict(value, bar, metric)


def paper_bars(groups) -> list[str]:
    """The paper's figures for the study's own models (TrainConfig's defaults): stm against Table 5 and section
    4.6, the paper's ordering of the models, MobileNetV2 at equal compute; each with its finish share."""
    lines = ["## The bars", ""]
    stm = _figures(groups, "stm", "train")
    if stm:
        paper_d, paper_r = PAPER_TRAIN["stm"]
        rate, dist = stm["eq2"].iqm.point, stm["distance"].iqm.point
        lines.append(
            f"- stm on the train corridor: finish IQM {100 * stm['finish'].iqm.point:.1f}%, Eq. 2 IQM "
            f"{100 * rate:.1f}% (bar {100 * paper_r:.1f}%: {rb.verdict(rate, paper_r, 'eq2')}), distance IQM "
            f"{dist:.1f} m (bar {paper_d} m: {rb.verdict(dist, paper_d, 'distance')}), {stm['eq2'].seeds} seed(s)."
        )
    stm_r = _figures(groups, "stm", "rearranged")
    if stm_r:
        r = stm_r["eq2"].iqm.point
        lines.append(
            f"- stm on the rearranged corridor: finish IQM {100 * stm_r['finish'].iqm.point:.1f}%, Eq. 2 IQM "
            f"{100 * r:.1f}% (bar: more than {100 * PAPER_REARRANGED_STM_RATE:.0f}%: "
            f"{_paper_verdict(r, PAPER_REARRANGED_STM_RATE, 'eq2', strictly=True)})."
            + _beside_randomised(groups, "rearranged")
        )
    models = ("stm", "continuous", "single", _mobilenet_group(groups))
    ranked = [(g, x) for g in models if (x := _figures(groups, g, "train"))]
    if len(ranked) > 1:
        ours = sorted(ranked, key=lambda gx: -gx[1]["eq2"].iqm.point)
        holds = "holds" if [g for g, _ in ours] == [g for g, _ in ranked] else "does not hold"
        cells = [f"{g} ({100 * x['eq2'].iqm.point:.1f}%, finish {100 * x['finish'].iqm.point:.1f}%)" for g, x in ours]
        lines.append(
            f"- Ordering by Eq. 2 IQM on the train corridor: {' > '.join(cells)}; the paper's order "
            f"{' > '.join(g for g, _ in ranked)} {holds} among the models run."
            + _budget_caveat(groups, [g for g, _ in ranked])
        )
    equal = _figures(groups, MOBILENET_EQUAL_TIME, "train")
    if equal and stm:
        lines.append(
            f"- MobileNetV2 at the default stm run's compute ({MOBILENET_EQUAL_TIME}, "
            f"{budget_label(groups[MOBILENET_EQUAL_TIME])}): {rb.figures_text(equal)} on the train corridor "
            f"against stm's {rb.figures_text(stm)}, {equal['eq2'].seeds} seed(s)."
        )
    missing = [g for g in ("stm", "continuous", "single", "mobilenet") if g not in groups]
    if len(missing) == 4 and len(lines) == 2:  # none of the paper's models (a screen): no bars to state
        return []
    if missing:
        lines.append(f"- Not in this study: {', '.join(missing)} (see the discussion).")
    rnd = _figures(groups, "stm_random", "random")
    if rnd:
        lines.append(
            f"- stm trained on randomised corridors, on held-out random corridors: {rb.figures_text(rnd)}, "
            f"{rnd['eq2'].seeds} seed(s)."
        )
    return [*lines, ""]


def _mobilenet_group(groups) -> str:
    """The MobileNetV2 runs the ordering ranks: those at the paper's 7,000 updates where the study has them."""
    return MOBILENET_PAPER_BUDGET if MOBILENET_PAPER_BUDGET in groups else "mobilenet"


def _beside_randomised(groups, family: str) -> str:
    """What stm trained on randomised corridors reaches on ``family``, to set beside a fixed-corridor bar."""
    rnd = _figures(groups, "stm_random", family)
    if not rnd:
        return ""
    seeds = rnd["eq2"].seeds
    return f" stm trained on randomised corridors (stm_random, {seeds} seed(s)) reaches {rb.figures_text(rnd)} there."


def _budget_caveat(groups, ranked: list[str]) -> str:
    """A sentence naming the ranked models trained at a budget other than the first one's (stm's)."""
    samples = {g: {(b["td3_updates"], b["batch_size"]) for b in map(budget, groups[g])} for g in ranked}
    first = ranked[0]
    other = [g for g in ranked[1:] if samples[g] != samples[first]]
    if not other:
        return ""
    parts = [f"{g}: {budget_label(groups[g])}" for g in other]
    return (
        f" Budgets differ ({first}: {budget_label(groups[first])}; {'; '.join(parts)}), "
        "so that part of the order compares budgets as much as models (see Budgets)."
    )


def recipe_section(groups, *, folder: Path | None = None) -> list[str]:
    """The recipes' bars (each group held to its plan) and the recipes side by side; empty where no group has one."""
    plans = rb.group_plans(groups, folder)
    lines = rb.bar_lines(groups, plans)
    if not lines:
        return []
    return ["## The recipes' bars", "", *lines, "", *rb.side_by_side(groups, plans)]


def _recipes_section(recipes: Path, out: Path, warn: Callable[[str], None]) -> list[str]:
    """The bars of the recipe runs under ``recipes`` (reported in full on ``RECIPES_PAGE``), for a study page whose
    own runs train with TrainConfig's defaults."""
    runs = load_study(recipes, on_skip=warn)
    if not runs:
        raise FileNotFoundError(f"--recipes: {recipes} holds no runs; collect the recipes' runs first")
    groups = groups_of(runs)
    plans = rb.group_plans(groups)
    bars = rb.bar_lines(groups, plans)
    if not bars:
        return []
    page = os.path.relpath(RECIPES_PAGE, out.parent)
    return [
        "## The whole-corridor recipes",
        "",
        "The runs above train with `TrainConfig`'s defaults, the paper's method as its sections 3 and 4 specify it. "
        f"The recipes (`recipes/config/recipe/`, docs/training.md) are reported in full in "
        f"[{RECIPES_PAGE.name}]({page}), from `{recipes}/`, the retired ones too; the curated recipes' bars, each an "
        "IQM over seeds of 100 test flights per corridor:",
        "",
        *bars,
        "",
        *rb.side_by_side(groups, plans),
    ]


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
            f"| {final['average_distance_m']:.1f} | {100 * final['average_avoidance_rate']:.1f}% "
            f"| {100 * final['success_rate']:.1f}% | {final['flights']} "
            f"| {summary['counters']['vae_updates']} | {summary['timing']['refresh']:.1f} |"
        )
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{', '.join(OPTION_FILES)} lack a field the table needs ({err!r})") from None


def options_table(options: Path, warn: Callable[[str], None]) -> list[str]:
    """The stale-latent and exploration options on stm (results/options/*: 8,000-frame runs, one seed)."""
    rows = []
    for run in sorted(p for p in options.iterdir() if (p / "final_eval.json").is_file()):
        try:
            rows.append(_option_row(run))
        except ValueError as err:
            warn(f"skipped option run {run.name}: {err}")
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
        "| Eq. 2 | finish | flights | VAE updates | refresh time (s) |",
        "|---" * 12 + "|",
        *rows,
        "",
    ]


def _runs_table(runs) -> list[str]:
    lines = [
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
    return [*lines, ""]


def _set_families(groups) -> list[tuple[str, str]]:
    """``(name, title)`` of each test set the groups' plans declare (``plan.sets``), in their order."""
    out = {}
    for plan in rb.group_plans(groups).values():
        for name, members in plan.sets.items():
            out.setdefault(name, f"Test set {name}: {', '.join(members)} (pooled; beyond the paper)")
    return list(out.items())


def _family_sections(groups) -> list[str]:
    lines = []
    sets = _set_families(groups)
    for family, title in [*FAMILIES, *sets]:
        table = summary_table(groups, family)
        if len(table) <= 2:
            continue
        lines += [f"## {title}", ""]
        if (family, title) in sets:
            lines += [
                "Each run's figure is the mean over the set's corridors, each flown as the run's plan says "
                "(`plan.flights`, else `eval.final_flights`); a test set chooses nothing.",
                "",
            ]
        lines += [*table, ""]
        per_obstacle = obstacle_table(groups, family)
        if per_obstacle:
            lines += [
                "Per obstacle, in flight order: times avoided of 100 flights (rate R_n), mean over seeds; the last "
                "obstacle's are the flights that finish.",
                "",
                *per_obstacle,
                "",
            ]
    best = [(f, t) for f, t in [*FAMILIES, *sets] if len(summary_table(groups, BEST + f)) > 2]
    if best:
        lines += [
            "## Checkpoint selection: best.pt beside latest.pt",
            "",
            "Each run's `best.pt` is the checkpoint with the highest Eq. 2 on its periodic evaluation (10 flights, "
            "start seeds 10000+, never the test seeds); `latest.pt` is where training ended. Both are flown on the "
            "same 100 test flights (`python recipes/evaluate.py RUN/best.pt ...`, into `eval_best/`). The tables "
            "above score `latest.pt`.",
            "",
        ]
        for family, title in best:
            lines += [f"### {title}: best.pt", "", *summary_table(groups, BEST + family), ""]
    return lines


def write_report(
    study: Path,
    out: Path,
    img: Path,
    options: Path | None = None,
    *,
    title: str = "Results",
    recipes: Path | None = None,
    warn: Callable[[str], None] = _warn_default,
) -> Path:
    """The study's page at ``out`` and its figures under ``img``. ``recipes``, a second study folder of the recipes'
    runs, adds their bars; where it is ``study`` itself the page is the recipes' own, with the retired recipes'
    history table.

    Raises:
        FileNotFoundError: ``study`` (or ``recipes``) holds no runs.
        ValueError: a run's recorded plan is not a valid plan.
    """
    runs = load_study(study, on_skip=warn)
    if not runs:
        raise FileNotFoundError(f"{study} holds no runs; train and --collect them first")
    groups = groups_of(runs)
    groups = {g: groups[g] for g in sorted(groups, key=lambda g: (ORDER.index(g) if g in ORDER else 99, g))}
    trained = {g: rs for g, rs in groups.items() if g != REFERENCE}
    rel = Path(os.path.relpath(img, out.parent))  # the figures' folder, as the page links it
    lines = [
        f"# {title}",
        "",
        f"Generated by `{COMMAND}` from `{study}/` on {time.strftime('%Y-%m-%d')}; the runs were made by "
        "`recipes/train.py` (each run's full configuration is its `config.json`) and collected with "
        "`python recipes/report.py --collect RUNS`. "
        "Every evaluation: 100 deterministic test flights per corridor, start jitter seeds 20000-20099 "
        "(`python recipes/evaluate.py RUN/latest.pt --layout L --flights 100`). Intervals: 95% stratified "
        "bootstrap over seeds (rliable); IQM = interquartile mean. A model with one seed shows its interval over "
        "the flights instead (marked). Finish: the share of flights that pass every obstacle. Held-out random "
        "corridors: the mean over the corridors evaluated.",
        "",
        *_runs_table(runs),
        *paper_bars(groups),
        *recipe_section(groups),
    ]
    own_page = recipes is not None and recipes.resolve() == study.resolve()
    if recipes is not None and not own_page:
        lines += _recipes_section(recipes, out, warn)
    if own_page:
        lines += rb.history_table(groups, rb.group_plans(groups))
    lines += _family_sections(groups)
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
        "(section 4.7), all collisions, and the flights that finish, mean over seeds (random: over corridors too).",
        "",
        *side_table(groups, [f for f, _ in FAMILIES]),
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
        lines += [f"`{COMMAND}` from the logged scalars (`{study}/*/scalars`).", ""]
    lines += _ends_section(trained, img, rel)
    lines += _depth_section(trained, img, rel)
    if options is not None and options.is_dir():
        lines += options_table(options, warn)
    discussion = study / "discussion.md"
    if discussion.is_file():
        lines += [discussion.read_text().strip(), ""]
    return write_text_atomic(out, "\n".join(lines))


def _depth_section(trained: dict, img: Path, rel: Path) -> list[str]:
    table, rho = depth_vs_avoidance(trained, img / "results_depth_vs_avoidance.png")
    if not table:
        return []
    return [
        "## Depth quality against avoidance, per obstacle",
        "",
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
