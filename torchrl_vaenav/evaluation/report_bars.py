"""The recipes' bars, read as data, and the report's lines about recipes.

A run whose ``config.json`` records a plan (:class:`~torchrl_vaenav.plan_config.PlanConfig`) is held to its own
``plan.bars`` on the flights of ``plan.checkpoint`` (``latest``: ``<run>/eval/``, ``best``: ``<run>/eval_best/``), by
the IQM over its recipe's first ``plan.seeds`` seeds, on corridor families (train, rearranged, the random-<N>
corridors pooled) and on the plan's named sets (``plan.sets``: each pooled); each recipe's entry says what chose its
checkpoint (``eval.layouts``: the validation corridors) and which corridors test it. Runs made before plans existed
are mapped by :data:`LEGACY_RECIPES` to the curated recipe they were (``recipes/config/recipe/<name>.yaml``), whose
plan is read from the YAML. Every other old recipe is retired: the report gives its figures in a history table, with
no bars.

Every figure of a recipe is given three ways: the finish share (flights that pass every obstacle), Equation 2 and
the mean distance (m); none alone.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path

from omegaconf import OmegaConf

from torchrl_vaenav.config import TrainConfig, not_learning
from torchrl_vaenav.evaluation.stats import SeedAggregate, seed_aggregate
from torchrl_vaenav.evaluation.study import (
    BEST,
    PAPER_REARRANGED_STM_RATE,
    PAPER_TRAIN,
    StudyRun,
    check_summary,
    run_summary,
)
from torchrl_vaenav.plan_config import BAR_FAMILIES, PlanConfig, corridor_of, expand_corridors, parse_bar, validate_plan
from torchrl_vaenav.sim.layouts import DRAWN_LAYOUTS

# old run folder group (results/confirm, made before runs recorded a plan) -> the curated recipe it was
LEGACY_RECIPES = {
    "stm_paper": "frozen",
    "stm_papernearmir": "papernearmir",
    "stm_best": "spread",
    "stm_allnearmir": "allnearmir",
}
METRICS = {"finish": "success_rate", "eq2": "average_avoidance_rate", "distance": "average_distance_m"}
LABELS = {"finish": "finish", "eq2": "Eq. 2", "distance": "distance"}
FAMILY_NAMES = {"train": "train corridor", "rearranged": "rearranged corridor", "random": "held-out random corridors"}
ORDER_MODELS = ("stm", "continuous", "single")  # the paper's order, best first
# What each configuration key a retired recipe changed does, read against the paper (sections 3 and 4;
# TrainConfig's defaults are the paper's method).
DEPARTURES = {
    "env.layout": "training corridors other than the paper's fixed train corridor",
    "env.start_spread": "a share of the training flights starts before a random obstacle slot, not at the start line",
    "env.train_share": "a share of the training resets on the train corridor",
    "env.shuffled_share": "a share of the training resets on the train corridor's obstacles in a new order",
    "env.curriculum": "the training resets' mix of train, shuffled and random corridors changes in stages over the run",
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
# the held-out corridors that the recipes were compared and chosen on before issue 42's protocol: a development set
DEVELOPMENT = ("random-1001", "random-1002", "random-1003")


def recipe_folder() -> Path:
    """``recipes/config/recipe/``: an installed wheel's copy (``torchrl_vaenav/recipes/``), else the checkout's."""
    package = Path(__file__).resolve().parents[1]
    for folder in (package / "recipes", package.parent / "recipes"):
        if (folder / "config" / "recipe").is_dir():
            return folder / "config" / "recipe"
    raise FileNotFoundError(f"no recipes/config/recipe/ beside {package}")


def recipe_plan(name: str, folder: Path | None = None) -> PlanConfig:
    """The ``plan`` of ``recipes/config/recipe/<name>.yaml``, merged over the plans of the recipes its defaults list
    names in Hydra's order (``_self_`` where it stands, else last). Only the plan nodes are read, so no resolver of
    the other nodes (``${vaenav_vae:...}``) is needed.

    Raises:
        FileNotFoundError: no such recipe (the message lists those there are).
        ValueError: a defaults entry that is not a recipe's name, or a plan :func:`validate_plan` refuses.
    """
    folder = recipe_folder() if folder is None else Path(folder)
    path = folder / f"{name}.yaml"
    if not path.is_file():
        raise FileNotFoundError(
            f"recipe {name!r}: no {path}; the recipes: {sorted(p.stem for p in folder.glob('*.yaml'))}"
        )
    node = OmegaConf.load(path)
    defaults = list(node.get("defaults", []))
    if "_self_" not in defaults:
        defaults.append("_self_")
    merged = OmegaConf.structured(PlanConfig)
    for entry in defaults:
        if entry == "_self_":
            merged = OmegaConf.merge(merged, node.get("plan", {}))
        elif isinstance(entry, str):
            merged = OmegaConf.merge(merged, OmegaConf.structured(recipe_plan(entry, folder)))
        else:
            raise ValueError(f"{path}: defaults entry {entry!r} is not a recipe's name")
    return validate_plan(OmegaConf.to_object(merged))


def config_plan(config: Mapping) -> PlanConfig | None:
    """The plan a run's ``config.json`` records, or ``None`` (a run made before plans)."""
    if "plan" not in config:
        return None
    try:
        plan = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(PlanConfig), config["plan"]))
    except Exception as err:  # omegaconf's errors: an unknown field or a wrong type
        raise ValueError(f"config.json's plan is not a PlanConfig ({err})") from None
    return validate_plan(plan)


def group_plans(groups: Mapping[str, Sequence[StudyRun]], folder: Path | None = None) -> dict[str, PlanConfig]:
    """``{group: plan}`` for the groups held to bars: their runs' recorded plan, else :data:`LEGACY_RECIPES`'.

    Raises:
        ValueError: the runs of one group record different plans.
    """
    out = {}
    for group, runs in groups.items():
        plans = [p for r in runs if (p := config_plan(r.config)) is not None]
        if plans:
            if any(p != plans[0] for p in plans):
                raise ValueError(f"the runs of {group} record different plans; give each recipe its own folder")
            out[group] = plans[0]
        elif group in LEGACY_RECIPES:
            out[group] = recipe_plan(LEGACY_RECIPES[group], folder)
    order = list(LEGACY_RECIPES.values())  # the paper's protocol first, the project's best last; then by name
    return dict(sorted(out.items(), key=lambda gp: (order.index(gp[1].recipe) if gp[1].recipe in order else -1, gp[0])))


def by_seed(runs: Sequence[StudyRun]) -> list[StudyRun]:
    return sorted(runs, key=lambda r: r.seed if r.seed is not None else -1)


def figures(runs: Sequence[StudyRun], family: str, sets: Mapping | None = None) -> dict[str, SeedAggregate] | None:
    """Finish share, Eq. 2 and distance over the seeds of ``runs`` on ``family`` (a corridor family, or a set of
    ``sets``, by default each run's recorded ``plan.sets``), ``None`` when none was flown."""
    rows = [s for r in runs if (s := run_summary(r, family, sets)) is not None]
    if not rows:
        return None
    return {metric: seed_aggregate([s[key] for s in rows]) for metric, key in METRICS.items()}


def value_text(metric: str, value: float) -> str:
    return f"{value:.1f} m" if metric == "distance" else f"{100 * value:.1f}%"


def verdict(value: float, bar: float, metric: str) -> str:
    """``"met"`` or ``"missed by 5.0 points"`` (``"missed by 3.8 m"`` for a distance)."""
    if value >= bar:
        return "met"
    return f"missed by {bar - value:.1f} m" if metric == "distance" else f"missed by {100 * (bar - value):.1f} points"


def figures_text(fig: Mapping[str, SeedAggregate], bars: Mapping[str, float] | None = None) -> str:
    """``"finish 55.0%, Eq. 2 94.8% (bar 86.4%: met), distance 34.9 m"``: IQMs, with a verdict where a bar holds."""
    cells = []
    for metric in METRICS:
        value = fig[metric].iqm.point
        cell = f"{LABELS[metric]} {value_text(metric, value)}"
        if bars and metric in bars:
            cell += f" (bar {value_text(metric, bars[metric])}: {verdict(value, bars[metric], metric)})"
        cells.append(cell)
    return ", ".join(cells)


def every_text(fig: Mapping[str, SeedAggregate], bars: Mapping[str, float]) -> str:
    """``" (each seed: finish 92.0%, 64.0%, 97.0%, bar 70.0%: missed by 6.0 points)"``: the bars every seed must
    meet (``"every <family>.<metric> >= <value>"``), judged by the least seed; ``""`` where there are none."""
    cells = []
    for metric, bar in bars.items():
        values = fig[metric].values
        shown = ", ".join(value_text(metric, v) for v in values)
        cells.append(f"{LABELS[metric]} {shown}, bar {value_text(metric, bar)}: {verdict(min(values), bar, metric)}")
    return f" (each seed: {'; '.join(cells)})" if cells else ""


def plan_families(plan: PlanConfig) -> list[str]:
    """The families a plan's figures are given on: train, rearranged and random (the random-<N> corridors pooled;
    left out where the plan's sets hold all of them and no bar names it), then the plan's sets."""
    in_sets = {s for members in plan.sets.values() for s in expand_corridors(members)}
    rnd = [s for s in expand_corridors(plan.corridors) if corridor_of(s)[0] == "random"]
    split = bool(rnd) and set(rnd) <= in_sets and not any(parse_bar(b, plan.sets)[0] == "random" for b in plan.bars)
    return [f for f in BAR_FAMILIES if not (split and f == "random")] + list(plan.sets)


def family_name(family: str, plan: PlanConfig | None = None) -> str:
    """``"train corridor"``, ``"held-out random corridors"``; a set ``"fresh set (random-5001..5010)"``."""
    if family in FAMILY_NAMES:
        return FAMILY_NAMES[family]
    members = plan.sets.get(family, []) if plan is not None else []
    return f"{family} set ({', '.join(members)})" if members else f"{family} set"


def split_line(runs: Sequence[StudyRun], plan: PlanConfig) -> str:
    """The validation/test split of a recipe's runs: what chose the checkpoint its figures read (``eval.layouts``
    from its first run's ``config.json``, else the training layout), the test corridors, which chose no checkpoint,
    and which of them chose recipes before (:data:`DEVELOPMENT`)."""
    ev, env = runs[0].config.get("eval", {}), runs[0].config.get("env", {})
    if plan.checkpoint == "best":
        layout = env.get("layout", "train")
        drawn = ", a new corridor per flight" if layout in DRAWN_LAYOUTS else ""
        where = ", ".join(ev.get("layouts") or []) or f"the training layout ({layout}{drawn})"
        rule = " by the finish share (eval.select=finish)" if ev.get("select") == "finish" else ""
        chose = f"best.pt chosen{rule} on {where}, {_each(ev.get('flights', '?'))} from seeds {ev.get('seed', '?')}"
    else:
        chose = "latest.pt, the run's end (no checkpoint chosen)"
    tests = [f"{c} ({_each(plan.flights[c])})" if c in plan.flights else c for c in plan.corridors]
    sets = "".join(f"; set {name}: {', '.join(members)}" for name, members in plan.sets.items())
    dev = [c for c in expand_corridors(plan.corridors) if c in DEVELOPMENT]
    chosen = f"; {', '.join(dev)} also chose recipes before issue 42 (a development set)" if dev else ""
    return f"    - split: {chose}; tests, which chose no checkpoint: {', '.join(tests)}{sets}{chosen}."


def check_figures(runs: Sequence[StudyRun], plan: PlanConfig):
    """``(figures, corridors, [(run, its summary)])`` over the check corridors of ``runs`` (``plan.check``'s, else
    those every run that flew some flew into ``check/``), or ``None`` where no run flew them all."""
    flown = [r for r in runs if r.checks]
    if plan.check:
        stems = expand_corridors(plan.check, name="plan.check")
    elif flown:
        stems = sorted(set.intersection(*(set(r.checks) for r in flown)), key=_corridor_key)
    else:
        return None
    rows = [(r, x) for r in runs if (x := check_summary(r, stems)) is not None]
    if not rows:
        return None
    return {metric: seed_aggregate([x[key] for _, x in rows]) for metric, key in METRICS.items()}, stems, rows


def check_line(runs: Sequence[StudyRun], plan: PlanConfig) -> str | None:
    """The check corridors' figures of a recipe's seeds (validation-side: they decide screens, choose no checkpoint
    and hold no bar): the IQM over the seeds that flew all of them, with each seed's finish share. The corridors are
    ``plan.check``'s, else (runs recorded before plans named check corridors) those every run flew into ``check/``.
    ``None`` where no run flew them."""
    found = check_figures(runs, plan)
    if found is None:
        return None
    fig, stems, rows = found
    flights = {len(recs) for r, _ in rows for s, recs in r.checks.items() if s in stems}
    each = _each(flights.pop()) if len(flights) == 1 else "flights differing between corridors"
    seeds = ", ".join(f"{r.seed}: {100 * x['success_rate']:.1f}%" for r, x in rows)
    lacking = [str(r.seed) for r in runs if all(r is not q for q, _ in rows)]
    few = f"; seed(s) {', '.join(lacking)} not flown on them" if lacking else ""
    return (
        f"    - check, validation-side ({_span(stems)}, {len(stems)} corridors, {each}; chose no checkpoint, holds no "
        f"bar): {figures_text(fig)}, IQM over {len(rows)} seed(s) (finish per seed {seeds}){few}."
    )


def _corridor_key(stem: str):
    layout, layout_seed = corridor_of(stem)
    return (str(layout), -1 if layout_seed is None else layout_seed)


def _span(stems: Sequence[str]) -> str:
    """``random-3021, ..., random-3070`` for a long list of corridors, else all of them."""
    return ", ".join(stems) if len(stems) <= 3 else f"{stems[0]}, ..., {stems[-1]}"


def _each(flights) -> str:
    return f"{flights} flight{'' if flights == 1 else 's'} each"


def recipe_lines(group: str, runs: Sequence[StudyRun], plan: PlanConfig) -> list[str]:
    """A recipe's bars over its first ``plan.seeds`` seeds, each met or missed by how much, with more seeds a line
    with the figures over all of them, and last its split (:func:`split_line`)."""
    prefix = BEST if plan.checkpoint == "best" else ""
    bars: dict[str, dict[str, float]] = {}  # family -> {metric: least IQM}
    every: dict[str, dict[str, float]] = {}  # family -> {metric: least value of each seed}
    for text in plan.bars:
        bar = parse_bar(text, plan.sets)
        (every if bar.every else bars).setdefault(bar.family, {})[bar.metric] = bar.value
    runs = by_seed(runs)
    held = runs[: plan.seeds]
    parts, met, total = [], 0, 0
    for family in plan_families(plan):
        fig, due, each = figures(held, prefix + family, plan.sets), bars.get(family, {}), every.get(family, {})
        total += len(due) + len(each)
        if fig is None:
            if due or each:
                parts.append(f"{family_name(family, plan)} not flown (its {len(due) + len(each)} bar(s): missed)")
            continue
        met += sum(fig[m].iqm.point >= v for m, v in due.items()) + sum(
            min(fig[m].values) >= v for m, v in each.items()
        )
        parts.append(f"{family_name(family, plan)} {figures_text(fig, due)}" + every_text(fig, each))
    beyond = overrides_text(runs, plan, unknown=False)
    source = "" if group == plan.recipe and not beyond else f" (runs `{group}`{beyond})"
    seeds = ", ".join(str(r.seed) for r in held)
    few = "" if len(held) >= plan.seeds else f"; the bars ask for {plan.seeds}"
    head = f"- {plan.recipe}{source}, {CHECKPOINTS[plan.checkpoint]}, IQM over seeds {seeds}{few}: "
    lines = [head + "; ".join(parts) + f". Bars met: {met} of {total}."]
    if len(runs) > len(held):
        every = [
            f"{family_name(f, plan)} {figures_text(x)}"
            for f in plan_families(plan)
            if (x := figures(runs, prefix + f, plan.sets))
        ]
        lines.append(f"    - over all {len(runs)} seeds: " + "; ".join(every) + ".")
    check = check_line(held, plan)
    return [*lines, *([check] if check else []), split_line(runs, plan)]


CHECKPOINTS = {"latest": "latest.pt", "best": "best.pt"}
CHECK_ROW = "check corridors (validation-side, no bar): finish IQM"  # the side-by-side table's row


def bar_lines(groups: Mapping[str, Sequence[StudyRun]], plans: Mapping[str, PlanConfig]) -> list[str]:
    """One entry per group held to bars (:func:`recipe_lines`), then the paper's ordering per recipe."""
    lines = [line for group, plan in plans.items() for line in recipe_lines(group, groups[group], plan)]
    return lines + orderings(groups)


def orderings(groups: Mapping[str, Sequence[StudyRun]]) -> list[str]:
    """The paper's ordering stm > continuous > single by Eq. 2 on the train corridor, per ``<model>_<recipe>``
    recipe that more than one of those models was run with, each with its finish share and distance."""
    split = [g.split("_", 1) for g in groups if "_" in g]
    recipes = sorted({rest for model, rest in split if model in ORDER_MODELS})
    lines = []
    for recipe in recipes:
        ranked = [(m, x) for m in ORDER_MODELS if (x := figures(groups.get(f"{m}_{recipe}", []), "train"))]
        if len(ranked) < 2:
            continue
        ours = sorted(ranked, key=lambda mx: -mx[1]["eq2"].iqm.point)
        holds = "holds" if [m for m, _ in ours] == [m for m, _ in ranked] else "does not hold"
        seeds = min(x["eq2"].seeds for _, x in ranked)
        asked = "" if seeds >= 3 else " (the bar asks for 3 seeds each)"
        cells = [f"{m} ({figures_text(x)}, {x['eq2'].seeds} seed(s))" for m, x in ours]
        lines.append(
            f"- Ordering under the {recipe} recipe, by Eq. 2 IQM on the train corridor: {' > '.join(cells)}"
            + f"; the paper's order {' > '.join(m for m, _ in ranked)} {holds}{asked}."
        )
    return lines


def side_by_side(groups: Mapping[str, Sequence[StudyRun]], plans: Mapping[str, PlanConfig]) -> list[str]:
    """The recipes held to bars in one table beside the paper's figures, each with its departures from the paper's
    method (``plan.departures``)."""
    if not plans:
        return []
    header = "| | the paper (stm) | " + " | ".join(f"{p.recipe}" for p in plans.values()) + " |"
    paper = {
        ("train", "eq2"): f"{100 * PAPER_TRAIN['stm'][1]:.1f}%",
        ("train", "distance"): f"{PAPER_TRAIN['stm'][0]} m",
        ("rearranged", "eq2"): f"about {100 * PAPER_REARRANGED_STM_RATE:.0f}%",
    }
    rows = {"runs": ["-"], "checkpoint": ["-"], "seeds": ["-"]}
    families = [*BAR_FAMILIES, *dict.fromkeys(name for p in plans.values() for name in p.sets)]
    for family in families:
        for metric in METRICS:
            rows[f"{family_name(family)}: {LABELS[metric]} IQM"] = [paper.get((family, metric), "-")]
    notes = []
    for group, plan in plans.items():
        prefix = BEST if plan.checkpoint == "best" else ""
        rows["runs"].append(f"`{group}`")
        rows["checkpoint"].append(CHECKPOINTS[plan.checkpoint])
        rows["seeds"].append(str(len(groups[group])))
        for family in families:
            fig = figures(groups[group], prefix + family, plan.sets)
            for metric in METRICS:
                cell = "not flown" if family in plan_families(plan) else "-"
                if fig is not None and family in plan_families(plan):
                    agg = fig[metric]
                    cell = agg.iqm.format(100, unit="%") if metric != "distance" else f"{agg.iqm.point:.1f} m"
                rows[f"{family_name(family)}: {LABELS[metric]} IQM"].append(cell)
        found = check_figures(groups[group], plan)
        cell = f"{found[0]['finish'].iqm.format(100, unit='%')} ({len(found[2])} seeds)" if found else "-"
        rows.setdefault(CHECK_ROW, ["-"] * (len(rows["runs"]) - 1)).append(cell)
        departures = "; ".join(plan.departures) or "none (the paper's method)"
        notes.append(f"- {plan.recipe} (runs `{group}`): {departures}{overrides_text(groups[group], plan)}.")
    if all(cell == "-" for cell in rows.get(CHECK_ROW, [])):  # no recipe's runs flew check corridors
        rows.pop(CHECK_ROW, None)
    counts = " (or as many as a plan's `plan.flights` gives)" if any(p.flights for p in plans.values()) else ""
    return [
        "## The recipes side by side",
        "",
        f"IQM over every seed of 100 test flights per corridor{counts} (95% bootstrap interval over seeds), with the "
        "checkpoint each recipe's plan names; finish = the share of flights that pass every obstacle. What each "
        "recipe changes from the paper's method (TrainConfig's defaults), as its plan states it, and what its runs set "
        "beyond the recipe (each run's config.json against the recipe as this checkout composes it, with the run's "
        "model):",
        "",
        *notes,
        "",
        header,
        "|---" * (2 + len(plans)) + "|",
        *(f"| {name} | " + " | ".join(cells) + " |" for name, cells in rows.items()),
        "",
    ]


def config_departures(config: Mapping) -> list[tuple[str, object, str]]:
    """``(key, value, what it does)`` for each option of a run's ``config`` that differs from ``TrainConfig``'s
    defaults (the paper's method), :data:`~torchrl_vaenav.config.NOT_LEARNING` left out; an option this checkout's
    ``TrainConfig`` lacks is named with :data:`UNKNOWN`."""
    defaults = asdict(TrainConfig())
    out = []
    for name, value in option_diff(config, defaults):
        section, key = name.split(".", 1)
        if name == "model.name":  # the model is a column of its own
            continue
        if key not in defaults.get(section, {}):
            out.append((name, value, UNKNOWN))
        else:
            default = json.dumps(defaults[section][key])
            out.append((name, value, DEPARTURES.get(name, f"changed from TrainConfig's default, {default}")))
    return out


def _same_option(name: str, value: object, recipe: object) -> bool:
    """Whether a run's ``value`` of option ``name`` is the recipe's; a recipe's frozen VAE (``recipes/vae/<x>.pt``)
    is the same file in another checkout."""
    if value == recipe:
        return True
    if name == "vae.init" and isinstance(value, str) and isinstance(recipe, str):
        ours, theirs = Path(value), Path(recipe)
        return ours.parent.parts[-2:] == theirs.parent.parts[-2:] == ("recipes", "vae") and ours.name == theirs.name
    return False


def option_diff(config: Mapping, recipe: Mapping) -> list[tuple[str, object]]:
    """``(key, value)`` for each option of a run's ``config`` that differs from ``recipe`` (both TrainConfig's sections
    as plain data), :data:`~torchrl_vaenav.config.NOT_LEARNING` left out."""
    out = []
    for section, values in config.items():
        if not_learning(section) or not isinstance(values, dict):
            continue
        theirs = recipe.get(section, {})
        for key, value in values.items():
            name = f"{section}.{key}"
            if not not_learning(name) and (key not in theirs or not _same_option(name, value, theirs[key])):
                out.append((name, value))
    return out


@functools.cache
def _composed(recipe: str, model: str) -> dict | str:
    """``recipes/config/recipe/<recipe>.yaml`` with ``model=<model>`` as this checkout composes it, or why not."""
    if not (recipe_folder() / f"{recipe}.yaml").is_file():
        return f"recipe {recipe} is not in recipes/config/recipe/"
    from torchrl_vaenav.__main__ import recipe_path
    from torchrl_vaenav.study import composed_recipe

    try:
        return composed_recipe(recipe, [f"model={model}"], recipe_path("train"), resolve=True)
    except (ValueError, FileNotFoundError) as err:
        return str(err)


def overrides_text(runs: Sequence[StudyRun], plan: PlanConfig, *, unknown: bool = True) -> str:
    """What ``runs`` set beyond their recipe (their command-line overrides, read as the difference between each
    run's ``config.json`` and the recipe composed today with the run's model): ``""`` for none, else
    ``"; beyond the recipe: `eval.flights=5`, ..."`` (per seed where the seeds differ); where the recipe does not
    compose here, why (``""`` without ``unknown``)."""
    if any("plan" not in run.config for run in runs):
        return ""  # runs made before plans: held to the curated recipe they were (LEGACY_RECIPES)
    diffs = {}
    for run in by_seed(runs):
        recipe = _composed(plan.recipe, run.model)
        if isinstance(recipe, str):
            return f"; what its runs set beyond the recipe is unknown ({recipe})" if unknown else ""
        diffs[run.seed] = ", ".join(f"`{k}={json.dumps(v)}`" for k, v in option_diff(run.config, recipe))
    if len(set(diffs.values())) == 1:
        only = next(iter(diffs.values()))
        return f"; beyond the recipe: {only}" if only else ""
    return "; beyond the recipe: " + "; ".join(f"seed {seed}: {d or 'nothing'}" for seed, d in diffs.items())


def history_table(groups: Mapping[str, Sequence[StudyRun]], plans: Mapping[str, PlanConfig]) -> list[str]:
    """The retired recipes (every group without a plan): what each changed, its figures on each corridor family
    (IQM over every seed; best.pt where it chose one on a periodic evaluation, ``eval.layouts``), no bars."""
    retired = {g: by_seed(rs) for g, rs in groups.items() if g not in plans and rs and rs[0].seed is not None}
    if not retired:
        return []
    families = [
        f
        for f in BAR_FAMILIES
        if any(run_summary(r, f) or run_summary(r, BEST + f) for rs in retired.values() for r in rs)
    ]
    lines = [
        "## Retired recipes",
        "",
        "The recipes tried on the way to the curated ones, kept as a record: no bars. Each row: what the recipe "
        "changed from TrainConfig's defaults (its first seed's config.json; the keys are explained below the "
        "table), and "
        "finish / Eq. 2 / distance IQM over its seeds (best.pt where the recipe chose one on a periodic evaluation).",
        "",
        "| recipe | model | what it changed | checkpoint | seeds | "
        + " | ".join(f"{FAMILY_NAMES[f]}: finish / Eq. 2 / distance" for f in families)
        + " |",
        "|---" * (5 + len(families)) + "|",
    ]
    used = {}
    for group, runs in retired.items():
        config = runs[0].config
        best = bool(config.get("eval", {}).get("layouts"))
        changes = config_departures(config)
        used.update((key, what) for key, _, what in changes)
        cells = []
        for family in families:
            fig = figures(runs, (BEST if best else "") + family)
            if fig is None:
                cells.append("-")
                continue
            cells.append(" / ".join(value_text(m, fig[m].iqm.point) for m in METRICS))
        changed = ", ".join(f"`{k}={json.dumps(v)}`" for k, v, _ in changes) or "none"
        lines.append(
            f"| {group} | {runs[0].model} | {changed} | {'best.pt' if best else 'latest.pt'} | {len(runs)} | "
            + " | ".join(cells)
            + " |"
        )
    legend = [f"- `{key}`: {what}" for key, what in sorted(used.items())]
    return [*lines, "", *legend, ""]
