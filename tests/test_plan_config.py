"""The corridor names a plan and ``eval.layouts`` share (ranges, the validation/test split), per-corridor flight
counts and named test sets (torchrl_vaenav.plan_config), and the one list of keys that change no training."""

import copy
import dataclasses
import json
import re
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from torchrl_vaenav.config import NOT_LEARNING, TrainConfig, not_learning, validate
from torchrl_vaenav.plan_config import (
    PlanConfig,
    check_corridors,
    corridor_of,
    expand_corridors,
    parse_bar,
    plan_flights,
    plan_sets,
    validate_plan,
)

ROOT = Path(__file__).resolve().parents[1]


def test_a_range_names_every_corridor_from_its_first_to_its_last():
    assert expand_corridors(["train", "random-3001..3003", "shuffled-7..7", "7-5-8"]) == [
        "train",
        "random-3001",
        "random-3002",
        "random-3003",
        "shuffled-7",
        "7-5-8",
    ]
    assert len(expand_corridors(["random-3001..3020"])) == 20
    with pytest.raises(ValueError, match=r"eval\.layouts: the range 'random-5\.\.4' runs backwards"):
        expand_corridors(["random-5..4"], name="eval.layouts")
    with pytest.raises(ValueError, match=r"'random-1\.\.3' is a range of corridors; one corridor is one of"):
        corridor_of("random-1..3")


def _config(layouts, corridors) -> TrainConfig:
    cfg = TrainConfig()
    cfg.eval.layouts, cfg.plan = layouts, dataclasses.replace(cfg.plan, corridors=corridors)
    return cfg


@pytest.mark.parametrize(
    ("layouts", "corridors", "message"),
    [
        (
            ["random-3001..3020", "random-1002"],
            ["train", "random-1001..1003"],
            "eval.layouts' random-1002 and plan.corridors' random-1001..1003 both name random-1002: a corridor that "
            "chooses best.pt cannot test it; drop it from one of them",
        ),
        (
            ["random-1..5"],
            ["random-5"],
            "eval.layouts' random-1..5 and plan.corridors' random-5 both name random-5",
        ),
        (["7-5-8"], ["train", "7-5-8"], "eval.layouts' 7-5-8 and plan.corridors' 7-5-8 both name 7-5-8"),
        (["shuffled-4"], ["shuffled-4"], "both name shuffled-4"),
    ],
)
def test_a_corridor_that_chooses_best_pt_is_no_test_corridor(layouts, corridors, message):
    with pytest.raises(ValueError) as info:
        validate(_config(layouts, corridors))
    assert str(info.value).startswith(message) or message in str(info.value)
    assert "\n" not in str(info.value)


def test_the_train_corridor_and_drawn_corridors_may_choose_beside_the_tests():
    """train is the corridor the paper trains and tests on (never held out); random and shuffled draw a new corridor
    from each periodic flight's seed (10000+), none of the test corridors' fixed seeds."""
    for layouts in (["train", "shuffled"], ["random", "random-3001..3020"], ["1-2-3-4-5-6-7-8-9"]):
        validate(_config(layouts, ["train", "rearranged", "random-1001..1003"]))
    validate(_config(["shuffled-1001"], ["random-1001"]))  # another corridor drawn from the same seed


def test_flights_per_corridor_and_named_sets():
    plan = validate_plan(
        PlanConfig(
            corridors=["train", "random-1001..1003", "random-5001..5003"],
            flights={"random-5001..5003": 30, "random-1002": 7},
            sets={"dev": ["random-1001..1003"], "fresh": ["random-5001..5003"]},
            bars=["fresh.finish >= 0.8", "dev.distance >= 34", "random.eq2 >= 0.8"],
        )
    )
    assert plan_flights(plan, 100) == {
        "train": 100,
        "random-1001": 100,
        "random-1002": 7,
        "random-1003": 100,
        "random-5001": 30,
        "random-5002": 30,
        "random-5003": 30,
    }
    assert plan_sets(plan) == {
        "dev": ["random-1001", "random-1002", "random-1003"],
        "fresh": ["random-5001", "random-5002", "random-5003"],
    }
    assert parse_bar("fresh.finish >= 0.8", plan.sets) == ("fresh", "finish", 0.8, False)
    with pytest.raises(ValueError, match=r"plan\.bars states every fresh\.finish twice"):
        validate_plan(dataclasses.replace(plan, bars=["every fresh.finish >= 0.7", "every fresh.finish >= 0.6"]))
    validate_plan(dataclasses.replace(plan, bars=["fresh.finish >= 0.8", "every fresh.finish >= 0.7"]))
    with pytest.raises(ValueError, match=r"plan\.flights gives a corridor two counts"):
        validate_plan(dataclasses.replace(plan, flights={"random-1001..1002": 3, "random-1002": 4}))


def to_config(*overrides) -> TrainConfig:
    from test_train_config import to_config as compose_config

    return compose_config(*overrides)


def test_allnearmir_val_declares_the_protocol_of_issue_42():
    cfg = to_config("recipe=allnearmir_val")
    base = to_config("recipe=allnearmir")
    assert cfg.eval.layouts == ["random-3001..3020"] and cfg.eval.flights == 5 and cfg.eval.select == "finish"
    assert cfg.plan.checkpoint == "best"
    validation = expand_corridors(cfg.eval.layouts)
    assert validation == [f"random-{n}" for n in range(3001, 3021)]
    flights = plan_flights(cfg.plan, cfg.eval.final_flights)
    assert not set(validation) & set(flights)
    assert plan_sets(cfg.plan) == {
        "dev": ["random-1001", "random-1002", "random-1003"],
        "fresh": [f"random-{n}" for n in range(5001, 5011)],
    }
    assert flights == {
        "train": 100,
        "rearranged": 100,
        **{f"random-{n}": 100 for n in (1001, 1002, 1003)},
        **{f"random-{n}": 30 for n in range(5001, 5011)},
    }
    assert sum(flights.values()) == 800
    bars = {(b.family, b.metric, b.every): b.value for b in (parse_bar(t, cfg.plan.sets) for t in cfg.plan.bars)}
    assert bars[("train", "finish", False)] == 0.95 and bars[("rearranged", "finish", False)] == 0.9
    assert bars[("fresh", "finish", False)] == bars[("dev", "finish", False)] == 0.8
    assert bars[("fresh", "distance", False)] == 34
    # issue 42: no seed under 70% on any test corridor family
    assert all(bars[(f, "finish", True)] == 0.7 for f in ("train", "rearranged", "dev", "fresh"))
    # everything but the split is allnearmir's
    same = dataclasses.replace(cfg, eval=base.eval, plan=base.plan, output_dir=base.output_dir)
    assert same == base


def test_the_recipe_refuses_a_validation_corridor_that_tests_in_one_line():
    with pytest.raises(ValueError, match=r"^eval\.layouts' random-1003 and plan\.corridors' random-1001\.\.1003"):
        to_config("recipe=allnearmir_val", "eval.layouts=[random-3001..3020,random-1003]")


def test_keys_that_change_no_training_are_one_list():
    """recipes/config/train.yaml's exclude_keys (a multirun job's folder name leaves them out) are read from
    NOT_LEARNING through the vaenav_unnamed_keys resolver: the run-name keys, then the keys marked as the same run."""
    sys.path.insert(0, str(ROOT / "recipes"))
    try:
        import train  # noqa: F401  (registers the resolvers)
    finally:
        sys.path.pop(0)
    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base="1.3"):
        cfg = compose("train", overrides=["resume=true", "device=cpu", "optim.compile=true"], return_hydra_config=True)
    keys = list(cfg.hydra.job.config.override_dirname.exclude_keys)
    same_run = [k for k, same in NOT_LEARNING.items() if same]
    assert keys == ["seed", "model", "recipe", *[k for k in same_run if k != "seed"]]
    assert cfg.hydra.job.override_dirname == "optim.compile=true"  # a speed lever keeps folders of its own
    fields = TrainConfig().to_dict()
    for key in NOT_LEARNING:
        section, _, name = key.partition(".")
        assert section in fields and (not name or name in fields[section]), key
    assert not_learning("logger") and not_learning("plan.bars") and not_learning("optim.compile")
    assert not not_learning("optim") and not not_learning("optim.mirror") and not not_learning("eval.layouts")


def test_corridor_layout_builds_the_corridor_a_name_stands_for():
    import numpy as np

    from torchrl_vaenav.plan_config import corridor_layout
    from torchrl_vaenav.sim.layouts import REARRANGED_ORDER, make_layout

    drawn = make_layout("random", np.random.default_rng(1003))
    built = corridor_layout("random-1003")
    assert built.order == drawn.order and [o.dy for o in built.obstacles] == [o.dy for o in drawn.obstacles]
    assert built.texture_style == drawn.texture_style and built.obstacles[1].dy != 0.0
    assert corridor_layout("rearranged").order == REARRANGED_ORDER and corridor_layout("7-5-8").order == (7, 5, 8)
    with pytest.raises(ValueError, match="is drawn anew at every flight"):
        corridor_layout("random")


def test_check_corridors_stand_apart_from_the_tests_and_from_the_corridors_that_choose_best_pt():
    """plan.check (validation-side, decides screens) never names a test corridor nor one of eval.layouts."""
    ok = PlanConfig(corridors=["train", "random-5001..5010"], check=["random-3021..3070"], check_flights=2)
    assert validate_plan(ok) is ok
    validate(_config(["random-3001..3020"], ["train"]))  # a plan without check corridors: as before
    cases = [
        (
            dict(check=["random-3021..3070", "random-5004"]),
            "plan.check's random-5004 and plan.corridors' random-5001..5010 both name random-5004: a check corridor "
            "decides screens, a test corridor decides nothing; drop it from one of them",
        ),
        (dict(check=["train"]), "plan.check's train and plan.corridors' train both name train"),
        (dict(check=["random-1..3", "random-2"]), "plan.check names a corridor twice: ['random-1..3', 'random-2']"),
        (dict(check=["random-3..1"]), "plan.check: the range 'random-3..1' runs backwards"),
        (dict(check=["nowhere"]), "plan.check: unknown test corridor 'nowhere'"),
        (dict(check="random-3021..3070"), "plan.check must be a list of corridors or ranges"),
        (dict(check=["random-3021"], check_flights=0), "plan.check_flights"),
        (dict(sets={"check": ["random-5001"]}), "plan.sets: 'check' is not a set name"),
    ]
    for change, message in cases:
        with pytest.raises(ValueError) as info:
            validate_plan(dataclasses.replace(ok, **change))
        assert str(info.value).startswith(message), str(info.value)
    cfg = _config(["random-3001..3021"], ["train"])
    cfg.plan = dataclasses.replace(cfg.plan, check=["random-3021..3070"])
    with pytest.raises(ValueError, match=r"^eval\.layouts' random-3001\.\.3021 and plan\.check's random-3021\.\.3070 "
                       r"both name random-3021: the check corridors measure the chosen checkpoint apart"):  # fmt: skip
        validate(cfg)
    assert check_corridors(ok) == {f"random-{n}": 2 for n in range(3021, 3071)}


def test_a_finished_run_flown_under_another_plan_records_it_and_refuses_another_training(tmp_path, monkeypatch):
    """recipes/train.py resume=true on a finished run: the flights its new plan lacks are flown and config.json
    records that plan; a change of what it learned, or of its budget, is refused in one line before any flight."""
    from torchrl_vaenav.checkpoint import CheckpointError

    sys.path.insert(0, str(ROOT / "recipes"))
    try:
        import train
    finally:
        sys.path.pop(0)
    flown = []
    monkeypatch.setattr(train, "fly_plan", lambda out, plan, **_: flown.append(("tests", plan.recipe)))
    monkeypatch.setattr(train, "fly_check", lambda out, plan, **_: flown.append(("check", plan.recipe)))
    cfg = TrainConfig()
    cfg.output_dir = str(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps(cfg.to_dict()))
    (tmp_path / "result.json").write_text("{}")
    for change, message in (
        (lambda c: setattr(c.optim, "mirror", 0.5), "optim.mirror: 0.0 -> 0.5"),
        (lambda c: setattr(c.collector, "total_frames", 2 * c.collector.total_frames), "collector.total_frames: "),
    ):
        other = copy.deepcopy(cfg)
        change(other)
        with pytest.raises(CheckpointError, match=f"finished under another configuration \\({re.escape(message)}"):
            train.fly_finished(other)
    assert flown == [] and json.loads((tmp_path / "config.json").read_text()) == cfg.to_dict()
    later = copy.deepcopy(cfg)
    later.plan = dataclasses.replace(cfg.plan, recipe="later", check=["random-3021..3022"])
    train.fly_finished(later)
    assert flown == [("tests", "later"), ("check", "later")]
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved == {**cfg.to_dict(), "plan": later.to_dict()["plan"]}
    assert saved["plan"]["check"] == ["random-3021..3022"]
