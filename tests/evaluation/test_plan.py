"""fly_plan flies each corridor of a plan as many times as the plan says (plan.flights, else eval.final_flights),
ranges written out, and the study driver finds every corridor's records."""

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
