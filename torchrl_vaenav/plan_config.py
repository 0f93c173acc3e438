"""How a recipe's runs are judged (:class:`PlanConfig`), and the corridor names its plan and ``eval.layouts`` share.

A corridor is named ``train``, ``rearranged``, by an order of obstacle ids (``7-5-8``) or as a fixed drawn corridor,
``random-<N>`` / ``shuffled-<N>`` (the corridor drawn from seed N; :func:`corridor_of`). A range
``random-3001..3020`` names the twenty corridors ``random-3001``, ..., ``random-3020``; :func:`expand_corridors`
reads it wherever a list of corridors is configured (``eval.layouts``, ``plan.corridors``, ``plan.flights``'
keys, ``plan.sets``, ``plan.check``).

The split (issue 42): the periodic evaluation's corridors (``eval.layouts``) choose ``best.pt``; the plan's test
corridors choose nothing. The plan's check corridors (``plan.check``) are validation-side too: flown after the tests
with the same checkpoint, they compare recipes (a screen's verdict), choose no checkpoint and hold no bar.
:func:`check_split` refuses a held-out corridor named on two of these sides.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from torchrl_vaenav.config_checks import choice, positive, seed, text
from torchrl_vaenav.sim.layouts import DRAWN_LAYOUTS, REARRANGED_ORDER, TRAIN_ORDER, Layout, make_layout, parse_order

PLAN_CHECKPOINTS = ("latest", "best")  # plan.checkpoint: latest.pt (the run's end) or best.pt (chosen on eval.layouts)
BAR_FAMILIES = ("train", "rearranged", "random")  # plan.bars: the corridors a bar holds on (random: random-<N> pooled)
BAR_METRICS = ("finish", "eq2", "distance")  # finish share, Equation 2, mean distance (m)
TEST_SEED = 20_000  # the first test flight's seed: test flights never share a seed with the periodic evaluation
EVAL_LAYOUTS = ("train", *DRAWN_LAYOUTS)  # eval.layouts besides fixed corridors (drawn ones: anew every flight)
RANGE = re.compile(r"(random|shuffled)-(\d+)\.\.(\d+)")  # random-3001..3020
SET_NAME = re.compile(r"[a-z][a-z0-9_]*")  # plan.sets' names: a bar's family ("fresh.finish >= 0.8")
# corridor families, the best- prefix and the check corridors' name
SET_RESERVED = ("train", "rearranged", "random", "shuffled", "best", "check")


@dataclass
class PlanConfig:
    """How a recipe's runs are judged: the test corridors flown after training, the checkpoint the figures read, and
    the bars. A recipe (``recipes/config/recipe/<name>.yaml``) declares it before its runs start; the run's
    ``config.json`` records it, and the report reads the bars from there. The test corridors choose nothing:
    ``best.pt`` is chosen on the periodic evaluation's corridors (``eval.layouts``, seeds ``eval.seed`` ...)."""

    recipe: str = "paper"  # the recipe's name (recipes/config/recipe/<name>.yaml); `paper` is TrainConfig's defaults
    # which checkpoint the test flights fly and the figures read: latest (latest.pt, into <run>/eval/) or best
    # (best.pt, into <run>/eval_best/)
    checkpoint: str = "latest"
    # the test corridors, eval.final_flights flights each (or plan.flights') from seeds `seed`, `seed + 1`, ...: train,
    # rearranged, an explicit order such as 7-5-8, random-<N> (the fixed random corridor drawn from seed N, held out
    # from training) or a range random-5001..5010 (ten corridors)
    corridors: list[str] = field(default_factory=lambda: ["train", "rearranged"])
    # flights per corridor where they differ from eval.final_flights: {corridor or range: flights}, e.g.
    # {"random-5001..5010": 30}; each key among plan.corridors
    flights: dict[str, int] = field(default_factory=dict)
    # named sets of test corridors, each reported pooled (the mean over its corridors) and held to bars by its name
    # ("fresh.finish >= 0.8"): {name: [corridors or ranges]}, e.g. {dev: [random-1001..1003]}
    sets: dict[str, list[str]] = field(default_factory=dict)
    seed: int = TEST_SEED  # the first test flight's seed (start jitter), a non-negative integer
    # the bars, each "<family>.<metric> >= <least value>": family train, rearranged, random (the random-<N> corridors
    # pooled) or a name of plan.sets; metric finish (share of flights that pass all nine obstacles), eq2 (Equation 2)
    # or distance (m); each held by the IQM over the first `seeds` seeds, or with "every " before it by each of them
    # ("every train.finish >= 0.7": no seed under 70%). A list, so that a recipe inheriting another replaces its bars
    bars: list[str] = field(default_factory=list)
    seeds: int = 3  # the seeds the bars are held over (IQM of the first `seeds` seeds)
    # validation-side check corridors (or ranges, e.g. [random-3021..3070]), flown after the tests with the same
    # checkpoint, `check_flights` flights each from seed `seed`, into <run>/check/: they decide screens between
    # recipes (each corridor counts once), choose no checkpoint and hold no bar; never a test corridor nor one of
    # eval.layouts. Empty: none
    check: list[str] = field(default_factory=list)
    check_flights: int = 2  # flights per check corridor
    # what the recipe changes against the paper's method, one short phrase each (the docs' recipe table)
    departures: list[str] = field(default_factory=list)


def expand_corridors(names, *, name: str = "plan.corridors") -> list[str]:
    """Corridor names with each range written out: ``["train", "random-1..3"]`` -> ``["train", "random-1",
    "random-2", "random-3"]``. Other names are kept as given (:func:`corridor_of` checks them).

    Raises:
        ValueError: ``names`` is not a list, or a range runs backwards.
    """
    if not isinstance(names, list | tuple):
        raise ValueError(f"{name} must be a list of corridors, got {names!r}")
    out = []
    for stem in names:
        match = RANGE.fullmatch(stem) if isinstance(stem, str) else None
        if match is None:
            out.append(stem)
            continue
        kind, first, last = match.group(1), int(match.group(2)), int(match.group(3))
        if last < first:
            raise ValueError(f"{name}: the range {stem!r} runs backwards; write {kind}-<first>..<last>, first <= last")
        out += [f"{kind}-{n}" for n in range(first, last + 1)]
    return out


def corridor_of(stem: str) -> tuple[str | tuple[int, ...], int | None]:
    """A test corridor's name -> ``(layout, layout_seed)``: ``train`` -> ``("train", None)``, ``random-1001`` ->
    ``("random", 1001)``, ``7-5-8`` -> ``((7, 5, 8), None)``.

    Raises:
        ValueError: a name that is neither a fixed layout nor ``random-<N>`` / ``shuffled-<N>`` (a range names several
            corridors: :func:`expand_corridors`).
    """
    accepted = "train, rearranged, an order of obstacle ids such as 7-5-8, or random-<N> / shuffled-<N> (N >= 0)"
    if not isinstance(stem, str):
        raise ValueError(f"a test corridor is a name ({accepted}), got {stem!r}")
    match = re.fullmatch(r"(random|shuffled)-(\d+)", stem)
    if match:
        return match.group(1), int(match.group(2))
    if RANGE.fullmatch(stem):
        raise ValueError(f"{stem!r} is a range of corridors; one corridor is one of: {accepted}")
    try:
        layout = parse_order(stem)
    except ValueError as err:
        raise ValueError(f"unknown test corridor {stem!r}: {err}; accepted: {accepted}") from None
    if layout in DRAWN_LAYOUTS:
        raise ValueError(f"test corridor {stem!r} is drawn anew at every flight; name a fixed one: {accepted}")
    return layout, None


def corridor_layout(stem: str) -> Layout:
    """The corridor a test corridor's name stands for, built: its obstacles (shifted, for ``random-<N>``) and its
    texture style. Raises what :func:`corridor_of` raises."""
    layout, layout_seed = corridor_of(stem)
    return make_layout(layout, None if layout_seed is None else np.random.default_rng(layout_seed))


def _same_corridor(stem: str):
    """What a fixed corridor is, whatever its name: ``rearranged`` and ``7-5-8-9-2-1-6-4-3`` are one corridor."""
    layout, layout_seed = corridor_of(stem)
    return {"train": TRAIN_ORDER, "rearranged": REARRANGED_ORDER}.get(layout, layout), layout_seed


def check_eval_layouts(layouts) -> None:
    """``eval.layouts``: null (the training layout), or distinct corridors the periodic evaluation flies to choose
    ``best.pt``: train, shuffled and random drawn anew at every flight, or fixed ones (``random-3001``, ranges,
    orders), never the rearranged corridor (a test corridor)."""
    if layouts is None:
        return
    accepted = f"{list(EVAL_LAYOUTS)}, random-<N> / shuffled-<N>, a range such as random-3001..3020, or an order"
    if not isinstance(layouts, list | tuple) or not layouts:
        raise ValueError(f"eval.layouts must be a non-empty list of {accepted}, or null; got {layouts!r}")
    stems = expand_corridors(layouts, name="eval.layouts")
    for stem in stems:
        if stem in EVAL_LAYOUTS:
            continue
        try:
            same = _same_corridor(stem)
        except ValueError as err:
            raise ValueError(f"eval.layouts: {err}") from None
        if same[0] == REARRANGED_ORDER:
            what = "" if stem == "rearranged" else " (the rearranged corridor)"
            raise ValueError(
                f"eval.layouts: {stem!r} is a test corridor{what}; a checkpoint chosen on it would be scored on its "
                f"own selection corridor. Accepted: {accepted}"
            )
    if len(set(stems)) != len(stems):
        raise ValueError(f"eval.layouts names a corridor twice: {list(layouts)}")


def _declared(names, stem: str) -> str:
    """The entry of ``names`` (a corridor or a range) that names ``stem``."""
    return next(entry for entry in names if stem in expand_corridors([entry]))


def check_split(layouts, plan: PlanConfig) -> None:
    """No held-out corridor both chooses ``best.pt`` (``eval.layouts``) and tests (``plan.corridors``) or checks it
    (``plan.check``). The train corridor may stand on the first two sides: it is the corridor the paper trains and
    tests on, never held out. (:func:`validate_plan` keeps ``plan.check`` apart from ``plan.corridors``.)"""
    if not layouts:
        return

    def held_out(stem: str) -> bool:
        return stem not in EVAL_LAYOUTS and _same_corridor(stem)[0] != TRAIN_ORDER

    why = "a corridor that chooses best.pt cannot test it"
    _refuse_shared(("eval.layouts", layouts), ("plan.corridors", plan.corridors), why, only=held_out)
    why = "the check corridors measure the chosen checkpoint apart from the corridors that chose it"
    _refuse_shared(("eval.layouts", layouts), ("plan.check", plan.check), why, only=held_out)


def _refuse_shared(first: tuple[str, list], second: tuple[str, list], why: str, *, only=lambda stem: True) -> None:
    """``ValueError`` where a corridor of ``first`` (``(field, names)``) for which ``only`` holds is also one of
    ``second``'s, whatever its name (``rearranged`` is ``7-5-8-9-2-1-6-4-3``)."""
    (a_field, a_names), (b_field, b_names) = first, second
    others = {_same_corridor(s): s for s in expand_corridors(b_names, name=b_field)}
    for stem in expand_corridors(a_names, name=a_field):
        other = others.get(_same_corridor(stem)) if only(stem) else None
        if other is not None:
            raise ValueError(
                f"{_owner(a_field)} {_declared(a_names, stem)} and {_owner(b_field)} {_declared(b_names, other)} both "
                f"name {stem}: {why}; drop it from one of them"
            )


def _owner(field_name: str) -> str:
    """``eval.layouts'``, ``plan.check's``."""
    return f"{field_name}'" if field_name.endswith("s") else f"{field_name}'s"


def plan_flights(plan: PlanConfig, flights: int) -> dict[str, int]:
    """``{corridor: flights}`` in the plan's order: ``plan.flights``' count where it names the corridor, else
    ``flights`` (``eval.final_flights``)."""
    counts = {stem: n for key, n in plan.flights.items() for stem in expand_corridors([key])}
    return {stem: counts.get(stem, flights) for stem in expand_corridors(plan.corridors)}


def check_corridors(plan: PlanConfig) -> dict[str, int]:
    """``{check corridor: flights}`` (``plan.check``, ranges written out; ``plan.check_flights`` each)."""
    return {stem: plan.check_flights for stem in expand_corridors(plan.check, name="plan.check")}


def plan_sets(plan: PlanConfig) -> dict[str, list[str]]:
    """``{set name: its corridors}``, ranges written out."""
    return {name: expand_corridors(members, name=f"plan.sets.{name}") for name, members in plan.sets.items()}


class Bar(NamedTuple):
    """One of ``plan.bars``: ``metric`` on ``family`` at least ``value``, held by the IQM over the seeds, or with
    ``every`` by each seed (the least of them)."""

    family: str
    metric: str
    value: float
    every: bool = False


def parse_bar(text: str, sets=()) -> Bar:
    """``"train.finish >= 0.9"`` -> ``Bar("train", "finish", 0.9)`` (the IQM over seeds holds it);
    ``"every train.finish >= 0.7"`` -> ``Bar("train", "finish", 0.7, every=True)`` (each seed holds it). ``sets``:
    the plan's set names, families too.

    Raises:
        ValueError: another shape, an unknown family or metric, or a share outside [0, 1].
    """
    families = [*BAR_FAMILIES, *sets]
    accepted = (
        f"'<family>.<metric> >= <value>' (the IQM over seeds) or 'every <family>.<metric> >= <value>' (each seed), "
        f"family in {families}, metric in {list(BAR_METRICS)}"
    )
    match = re.fullmatch(r"\s*(every\s+)?(\w+)\.(\w+)\s*>=\s*([0-9.]+)\s*", text) if isinstance(text, str) else None
    if match is None:
        raise ValueError(f"plan.bars: cannot read {text!r}; accepted: {accepted}")
    family, metric = match.group(2), match.group(3)
    choice("plan.bars (corridor family or set)", family, families)
    choice(f"plan.bars ({text!r}: metric)", metric, BAR_METRICS)
    try:
        value = float(match.group(4))
    except ValueError:
        raise ValueError(f"plan.bars: {match.group(4)!r} in {text!r} is not a number") from None
    if metric != "distance" and value > 1:
        raise ValueError(f"plan.bars: {family}.{metric} is a share in [0, 1], got {value!r}")
    return Bar(family, metric, value, every=match.group(1) is not None)


def validate_plan(plan: PlanConfig) -> PlanConfig:
    """Check a recipe's evaluation plan; ``ValueError`` naming the field and what is accepted."""
    text("plan.recipe", plan.recipe)
    choice("plan.checkpoint", plan.checkpoint, PLAN_CHECKPOINTS)
    if not isinstance(plan.corridors, list | tuple) or not plan.corridors:
        raise ValueError(f"plan.corridors must be a non-empty list of test corridors, got {plan.corridors!r}")
    corridors = _named_corridors(plan.corridors, "plan.corridors")
    _validate_flights(plan, corridors)
    _validate_sets(plan, corridors)
    _validate_check(plan)
    seed("plan.seed", plan.seed)
    positive("plan.seeds", plan.seeds, integer=True)
    if not isinstance(plan.bars, list | tuple):
        raise ValueError(f"plan.bars must be a list of '<family>.<metric> >= <value>', got {plan.bars!r}")
    seen = set()
    for bar in plan.bars:
        family, metric, _, every = parse_bar(bar, plan.sets)
        if (family, metric, every) in seen:
            raise ValueError(f"plan.bars states {'every ' if every else ''}{family}.{metric} twice")
        seen.add((family, metric, every))
        if family == "random" and not any(corridor_of(s)[0] == "random" for s in corridors):
            raise ValueError("plan.bars: random holds on held-out random corridors; add random-<N> to plan.corridors")
        if family in ("train", "rearranged") and family not in corridors:
            raise ValueError(f"plan.bars: {family} is not a corridor the plan flies; add it to plan.corridors")
    if not isinstance(plan.departures, list | tuple) or not all(isinstance(d, str) and d for d in plan.departures):
        raise ValueError(f"plan.departures must be a list of non-empty strings, got {plan.departures!r}")
    return plan


def _named_corridors(names, field_name: str) -> list[str]:
    """``names`` (``plan.corridors`` or ``plan.check``) with ranges written out, each a corridor, none twice."""
    stems = expand_corridors(names, name=field_name)
    for stem in stems:
        try:
            corridor_of(stem)
        except ValueError as err:
            raise ValueError(f"{field_name}: {err}") from None
    if len(set(stems)) != len(stems):
        raise ValueError(f"{field_name} names a corridor twice: {list(names)}")
    return stems


def _validate_flights(plan: PlanConfig, corridors: list[str]) -> None:
    if not isinstance(plan.flights, dict):
        raise ValueError(f"plan.flights must be a mapping {{corridor or range: flights}}, got {plan.flights!r}")
    counted = []
    for key, flights in plan.flights.items():
        positive(f"plan.flights[{key!r}]", flights, integer=True)
        stems = expand_corridors([key], name="plan.flights")
        missing = [s for s in stems if s not in corridors]
        if missing:
            raise ValueError(f"plan.flights: {key!r} names {missing[0]}, not a corridor of plan.corridors")
        counted += stems
    if len(set(counted)) != len(counted):
        raise ValueError(f"plan.flights gives a corridor two counts: {list(plan.flights)}")


def _validate_sets(plan: PlanConfig, corridors: list[str]) -> None:
    if not isinstance(plan.sets, dict):
        raise ValueError(f"plan.sets must be a mapping {{name: [corridors or ranges]}}, got {plan.sets!r}")
    for name, members in plan.sets.items():
        if not isinstance(name, str) or not SET_NAME.fullmatch(name) or name in SET_RESERVED:
            raise ValueError(
                f"plan.sets: {name!r} is not a set name: lower-case letters, digits and _, starting with a letter, "
                f"none of {list(SET_RESERVED)}"
            )
        stems = expand_corridors(members, name=f"plan.sets.{name}")
        if not stems:
            raise ValueError(f"plan.sets.{name} is empty; name its corridors")
        missing = [s for s in stems if s not in corridors]
        if missing:
            raise ValueError(f"plan.sets.{name}: {missing[0]} is not a corridor of plan.corridors")
        if len(set(stems)) != len(stems):
            raise ValueError(f"plan.sets.{name} names a corridor twice: {list(members)}")


def _validate_check(plan: PlanConfig) -> None:
    if not isinstance(plan.check, list | tuple):
        raise ValueError(f"plan.check must be a list of corridors or ranges (random-3021..3070), got {plan.check!r}")
    positive("plan.check_flights", plan.check_flights, integer=True)
    _named_corridors(plan.check, "plan.check")
    why = "a check corridor decides screens, a test corridor decides nothing"
    _refuse_shared(("plan.check", plan.check), ("plan.corridors", plan.corridors), why)
