"""fly_plan flies each corridor of a plan as many times as the plan says (plan.flights, else eval.final_flights),
ranges written out, and the study driver finds every corridor's records."""

import dataclasses
import json
from types import SimpleNamespace

from test_study import TRAIN, records

from torchrl_vaenav import study as driver
from torchrl_vaenav.evaluation import plan as plan_module
from torchrl_vaenav.evaluation.records import FlightRecord, records_to_json
from torchrl_vaenav.plan_config import PlanConfig


def fake_agent(path):
    return SimpleNamespace(config=SimpleNamespace(model=SimpleNamespace(name="stm")), frames=100)


def test_fly_plan_flies_each_corridor_as_many_times_as_the_plan_says(tmp_path, monkeypatch):
    flown = {}

    def fly_corridor(agent, stem, seeds, **_):
        flown[stem] = list(seeds)
        return [FlightRecord(s, TRAIN, 36.0, 9, -1, False, 180, True) for s in seeds]

    monkeypatch.setattr("torchrl_vaenav.agent_io.load_agent", fake_agent)
    monkeypatch.setattr(plan_module, "fly_corridor", fly_corridor)
    plan = PlanConfig(corridors=["train", "random-5001..5003"], flights={"random-5001..5003": 3}, seed=20_000)
    (tmp_path / "latest.pt").write_bytes(b"")
    summaries = plan_module.fly_plan(tmp_path, plan, flights=2, progress=False)
    assert list(summaries) == ["train", "random-5001", "random-5002", "random-5003"]
    assert flown == {"train": [20000, 20001], **{f"random-{n}": [20000, 20001, 20002] for n in (5001, 5002, 5003)}}
    assert [summaries[s]["flights"] for s in summaries] == [2, 3, 3, 3]
    # flown again, the written records are read, not flown
    flown.clear()
    assert plan_module.fly_plan(tmp_path, plan, flights=2, progress=False) == summaries and flown == {}


def test_the_study_driver_finds_every_corridor_of_a_range(tmp_path):
    run = tmp_path / "allnearmir_val__stm__0"
    (run / "eval_best").mkdir(parents=True)
    plan = {"recipe": "x", "checkpoint": "best", "corridors": ["train", "random-1..2"]}
    (run / "config.json").write_text(json.dumps({"plan": plan, "eval": {"final_flights": 2}}))
    (run / "result.json").write_text("{}")
    for stem in ("train", "random-1"):
        (run / "eval_best" / f"{stem}.records.json").write_text(records_to_json({"stm": records([9, 9])}))
    assert driver.run_status(run) == "test flights missing: random-2"


def test_fly_check_flies_the_check_corridors_into_their_own_folder(tmp_path, monkeypatch):
    """plan.check: check_flights flights each from plan.seed, with plan.checkpoint's file, into <run>/check/ (no
    flight-end figures), read again where flown; the driver counts a run without them as unfinished."""
    flown = {}

    def fly_corridor(agent, stem, seeds, **_):
        flown[stem] = list(seeds)
        return [FlightRecord(s, TRAIN, 12.0, 3, 4, False, 60, False) for s in seeds]

    loaded = []
    monkeypatch.setattr("torchrl_vaenav.agent_io.load_agent", lambda path: loaded.append(path.name) or fake_agent(path))
    monkeypatch.setattr(plan_module, "fly_corridor", fly_corridor)
    plan = PlanConfig(checkpoint="best", corridors=["train"], check=["random-3021..3023"], check_flights=2, seed=7)
    (tmp_path / "best.pt").write_bytes(b"")
    summaries = plan_module.fly_check(tmp_path, plan, progress=False)
    assert list(summaries) == ["random-3021", "random-3022", "random-3023"] and loaded == ["best.pt"]
    assert flown == {f"random-{n}": [7, 8] for n in (3021, 3022, 3023)}
    assert sorted(p.name for p in (tmp_path / "check").iterdir()) == sorted(
        f"random-{n}.{ext}" for n in (3021, 3022, 3023) for ext in ("csv", "md", "records.json")
    )
    assert not (tmp_path / "eval_best").exists()
    flown.clear()
    assert plan_module.fly_check(tmp_path, plan, progress=False) == summaries and flown == {}
    assert plan_module.fly_check(tmp_path, PlanConfig(), progress=False) == {}  # no check corridors: nothing flown

    (tmp_path / "eval_best").mkdir()
    (tmp_path / "eval_best" / "train.records.json").write_text(records_to_json({"stm": records([9, 9])}))
    config = {"plan": dataclasses.asdict(plan), "eval": {"final_flights": 2}}
    (tmp_path / "config.json").write_text(json.dumps(config))
    (tmp_path / "result.json").write_text("{}")
    assert driver.run_status(tmp_path) is None
    (tmp_path / "check" / "random-3022.records.json").unlink()
    assert driver.run_status(tmp_path) == "check flights missing: 1 of 3 corridors"
