"""The study driver (``python -m torchrl_vaenav study``) and the one test-flight function it and ``train()`` share."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from smoke import smoke

from torchrl_vaenav.checkpoint import CheckpointError
from torchrl_vaenav.config import PlanConfig
from torchrl_vaenav.evaluation.plan import fly_plan
from torchrl_vaenav.evaluation.records import FlightRecord, records_from_json, records_to_json
from torchrl_vaenav.study import (
    Study,
    command,
    composed_recipe,
    extension_sources,
    parse,
    run_status,
    start_extensions,
    summary_lines,
)
from torchrl_vaenav.training import train

ROOT = Path(__file__).resolve().parents[1]
# the smallest run the recipes' Hydra config can make (preset=smoke, then smaller still)
TINY = [
    "preset=smoke",
    "collector.total_frames=200",
    "collector.init_random_frames=100",
    "optim.utd_ratio=0.2",
    "replay_buffer.capacity=1000",
    "eval.final_flights=2",
    "eval.every_frames=100",
]


def study(*args, cwd=ROOT, timeout=900):
    return subprocess.run(
        [sys.executable, "-m", "torchrl_vaenav", "study", *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_parse_the_drivers_words_and_pass_the_rest_to_every_run(tmp_path):
    s, dry = parse(["recipe=spread", "seeds=0,2", f"root={tmp_path}", "preset=quick", "--dry-run"])
    assert (s.recipe, s.seeds, s.lanes, s.models, s.overrides, dry) == (
        "spread",
        (0, 2),
        2,
        None,
        ("preset=quick",),
        True,
    )
    assert s.folder == tmp_path / "spread__preset-quick"
    assert [d.name for d in s.run_dirs("stm")] == ["stm__0", "stm__2"]
    words = command(s, ROOT / "recipes" / "train.py")
    assert words[2:4] == ["-m", "recipe=spread"] and "seed=0,2" in words and "hydra.launcher.n_jobs=2" in words
    assert f"output_dir={s.folder}/${{model.name}}__${{seed}}" in words and "resume=true" in words


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["seeds=0"], r"recipe=<name> is required"),
        (["recipe=spread", "seed=1"], r"the study sets seed itself; use seeds=\.\.\."),
        (["recipe=spread", "seeds=0,0"], r"seeds= names a seed twice"),
        (["recipe=spread", "seeds=a"], r"seeds= takes comma-separated non-negative integers"),
        (["recipe=spread", "lanes=0"], r"lanes= takes one positive integer"),
        (["recipe=../x"], r"recipe= takes a recipe's name"),
    ],
)
def test_bad_words_are_refused_with_what_is_accepted(argv, match):
    with pytest.raises(ValueError, match=match):
        parse(argv)


def test_a_recipe_composes_with_its_overrides_or_says_hydras_reason():
    train_py = ROOT / "recipes" / "train.py"
    cfg = composed_recipe("allnearmir_val", ["model=single", "eval.flights=5"], train_py, resolve=True)
    assert cfg["model"]["name"] == "single" and cfg["eval"]["flights"] == 5
    assert cfg["vae"]["init"] == str(ROOT / "recipes" / "vae" / "bothnear4.pt")  # ${vaenav_vae:...} resolved
    with pytest.raises(ValueError, match=r"recipe=allnearmir_val does not compose: .*eval\.nosuch"):
        composed_recipe("allnearmir_val", ["eval.nosuch=1"], train_py)


def test_help_documents_the_driver():
    out = study("--help")
    assert out.returncode == 0
    for word in ("recipe=", "seeds=", "models=", "lanes=", "root=", "--dry-run", "resume"):
        assert word in out.stdout


def test_train_flies_the_plan_with_the_seeds_and_file_names_of_evaluate(tmp_path):
    """train()'s test flights and recipes/evaluate.py's are one function: the same seeds, the same flights."""
    cfg = smoke(tmp_path, "single")
    cfg.plan.corridors, cfg.eval.final_flights = ["train", "random-1001"], 2
    result = train(cfg)
    run = Path(cfg.output_dir)
    assert list(result.test) == ["train", "random-1001"]
    assert json.loads((run / "final_eval.json").read_text())["corridors"] == result.test
    ours = records_from_json((run / "eval" / "train.records.json").read_text())
    assert [r.seed for r in next(iter(ours.values()))] == [20000, 20001]
    out = subprocess.run(
        [sys.executable, "recipes/evaluate.py", run / "latest.pt", "--flights", "2", "--out", tmp_path / "again"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    theirs = records_from_json((tmp_path / "again" / "train.records.json").read_text())
    assert theirs == ours  # same policy name, seeds and flights
    assert "finish share" in (run / "eval" / "train.md").read_text()
    # flown again, the written corridors are read, not flown: a missing one is flown alone
    (run / "eval" / "random-1001.records.json").unlink()
    before = (run / "eval" / "train.records.json").stat().st_mtime_ns
    again = fly_plan(run, cfg.plan, flights=2, progress=False)
    assert again == result.test and (run / "eval" / "train.records.json").stat().st_mtime_ns == before
    # two processes (eval.final_workers=2) fly the same flights, record for record
    for stem in ("train", "random-1001"):
        (run / "eval" / f"{stem}.records.json").unlink()
    assert fly_plan(run, cfg.plan, flights=2, progress=False, workers=2) == result.test
    assert records_from_json((run / "eval" / "train.records.json").read_text()) == ours
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        fly_plan(run, cfg.plan, flights=2, workers=0)
    with pytest.raises(ValueError, match="flights must be a positive integer"):
        fly_plan(run, cfg.plan, flights=0)
    (run / "best.pt").unlink(missing_ok=True)
    with pytest.raises(CheckpointError, match="best.pt"):
        fly_plan(run, PlanConfig(checkpoint="best", corridors=["train"]), flights=1)


def _flights(passed: list[int]) -> list[FlightRecord]:
    return [
        FlightRecord(20000 + i, tuple(range(1, 10)), 4.0 * n, n, -1 if n == 9 else 1, False, 10, n == 9)
        for i, n in enumerate(passed)
    ]


def test_the_summary_pools_each_named_test_set_and_lists_the_other_corridors(tmp_path):
    """One line per corridor outside plan.sets, one per set: the mean over its corridors, as the report pools."""
    plan = {"checkpoint": "best", "corridors": ["train", "random-5001..5002"], "sets": {"fresh": ["random-5001..5002"]}}
    (tmp_path / "config.json").write_text(json.dumps({"plan": plan}))
    (tmp_path / "eval_best").mkdir()
    flights = {"train": [9, 9, 9, 9], "random-5001": [9, 9, 3, 0], "random-5002": [9, 0]}  # finish 4/4, 2/4, 1/2
    for stem, passed in flights.items():
        (tmp_path / "eval_best" / f"{stem}.records.json").write_text(records_to_json({"p": _flights(passed)}))
    lines = summary_lines(tmp_path)
    assert len(lines) == 2, lines
    assert lines[0].split()[:3] == ["train", "finish", "100.0%"] and "(4 flights of best.pt)" in lines[0]
    # fresh: finish (50% + 50%) / 2 = 50%; distance (21 + 18) / 2 = 19.5 m, not the 20 m of the 6 flights pooled
    assert lines[1].split()[:3] == ["fresh", "finish", "50.0%"], lines[1]
    assert "distance 19.5 m" in lines[1] and "(6 flights of best.pt, 2 corridors pooled)" in lines[1]


def test_the_summary_ends_with_the_validation_figures_that_chose_best_pt(tmp_path):
    plan = {"checkpoint": "best", "corridors": ["train"]}
    ev = {"layouts": ["random-3001..3020"], "select": "finish"}
    (tmp_path / "config.json").write_text(json.dumps({"plan": plan, "eval": ev}))
    (tmp_path / "eval_best").mkdir()
    (tmp_path / "eval_best" / "train.records.json").write_text(records_to_json({"p": _flights([9, 3])}))
    best = {
        "success_rate": 0.25,
        "average_avoidance_rate": 0.5,
        "average_distance_m": 20.0,
        "flights": 40,
        "frames": 35000,
    }
    (tmp_path / "result.json").write_text(json.dumps({"counters": {}, "best_eval": best}))
    lines = summary_lines(tmp_path)
    assert len(lines) == 2 and lines[1].split()[:3] == ["validation", "finish", "25.0%"], lines
    assert "Eq. 2  50.0%  distance 20.0 m" in lines[1]
    assert "(40 flights on random-3001..3020 at frame 35000: best.pt, chosen by eval.select=finish)" in lines[1]
    (tmp_path / "result.json").write_text(json.dumps({"counters": {}, "best_eval": None}))  # none scored
    assert len(summary_lines(tmp_path)) == 1


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_a_study_goes_on_past_a_failed_run_names_it_and_resumes(tmp_path):
    root = tmp_path / "study"
    s = Study(recipe="spread", seeds=(0, 1), models=None, lanes=2, root=root, overrides=tuple(TINY))
    broken = s.folder / "stm__1"
    broken.mkdir(parents=True)
    (broken / "latest.pt").write_bytes(b"not a checkpoint")  # resume=true: this run's job fails on it
    out = study("recipe=spread", "seeds=0,1", f"root={root}", *TINY, cwd=tmp_path)
    assert out.returncode == 1, out.stdout + out.stderr[-3000:]
    assert "1 of 2 run(s) failed or are incomplete: stm__1" in out.stderr
    assert f"{broken}: " in out.stdout and "latest.pt" in (broken / "error.txt").read_text()
    done = s.folder / "stm__0"
    assert run_status(done) is None and "train        finish" in out.stdout
    for stem in ("train", "rearranged"):  # the spread recipe's plan: latest.pt on both corridors
        assert len(next(iter(records_from_json((done / "eval" / f"{stem}.records.json").read_text()).values()))) == 2
    # the broken run repaired, the same command resumes: the finished run is not trained again
    (broken / "latest.pt").unlink()
    result = (done / "result.json").read_bytes()
    out = study("recipe=spread", "seeds=0,1", f"root={root}", *TINY, cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr[-3000:]
    assert (done / "result.json").read_bytes() == result and run_status(broken) is None
    assert "finished already" in (s.folder / "study.log").read_text()


def _finished_run(folder: Path) -> None:
    for name in ("latest.pt", "best.pt", "result.json", "summary.json", "config.json"):
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(name)
    for name in ("eval_best/train.records.json", "csv/scalars/eval/success_rate.csv", "replay_buffer-200-ab/meta"):
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(name)


def test_extend_starts_the_missing_runs_from_copies_without_their_test_flights(tmp_path):
    origin = tmp_path / "old" / "spread"
    _finished_run(origin / "stm__0")
    _finished_run(origin / "stm__1")
    s, _ = parse(["recipe=spread", "seeds=0,1", f"root={tmp_path / 'new'}", f"extend={origin}"])
    runs = s.run_dirs("stm")
    (runs[1] / "latest.pt").parent.mkdir(parents=True)
    (runs[1] / "latest.pt").write_text("extended before")  # copied by an earlier call: resumes where it is
    sources = extension_sources(s, runs)
    assert sources == {runs[0]: origin / "stm__0"}
    start_extensions(sources)
    kept = sorted(str(p.relative_to(runs[0])) for p in runs[0].rglob("*") if p.is_file())
    assert kept == [
        "best.pt", "config.json", "csv/scalars/eval/success_rate.csv", "latest.pt", "replay_buffer-200-ab/meta"
    ]  # fmt: skip
    assert (origin / "stm__0" / "result.json").is_file() and (origin / "stm__0" / "eval_best").is_dir()
    assert (runs[1] / "latest.pt").read_text() == "extended before"


@pytest.mark.parametrize(
    ("words", "match"),
    [
        (["extend=nowhere"], "extend=nowhere: no such study folder"),
        (["extend={origin}", "seeds=0,3"], "has no run to start from for .*stm__3 \\(no latest.pt\\)"),
    ],
)
def test_extend_names_what_it_cannot_start_from(tmp_path, words, match):
    origin = tmp_path / "old"
    _finished_run(origin / "stm__0")
    s, _ = parse(["recipe=spread", f"root={tmp_path / 'new'}", *(w.format(origin=origin) for w in words)])
    with pytest.raises(FileNotFoundError, match=match):
        extension_sources(s, s.run_dirs("stm"))


def test_extend_refuses_the_studys_own_folder(tmp_path):
    with pytest.raises(ValueError, match="extend= names this study's own folder"):
        parse(["recipe=spread", f"root={tmp_path}", f"extend={tmp_path / 'spread'}"])


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_a_study_extends_the_runs_of_another_to_a_larger_budget(tmp_path):
    root, kept = tmp_path / "study", "replay_buffer.keep_last_dump=true"
    out = study("recipe=spread", "seeds=0", "lanes=1", f"root={root}", *TINY, kept, cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr[-3000:]
    origin = Study("spread", (0,), None, 1, root, (*TINY, kept)).folder
    before = (origin / "stm__0" / "result.json").read_bytes()
    longer = [*(w for w in TINY if not w.startswith("collector.total_frames")), "collector.total_frames=300", kept]
    out = study("recipe=spread", "seeds=0", "lanes=1", f"root={root}", *longer, f"extend={origin}", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr[-3000:]
    assert "starts from" in out.stdout and "with its replay buffer dump replay_buffer-200-" in out.stdout
    run = Study("spread", (0,), None, 1, root, tuple(longer)).folder / "stm__0"
    assert json.loads((run / "result.json").read_text())["counters"]["frames"] == 300, "continued, not restarted"
    assert run_status(run) is None  # its own test flights, flown after the extension
    assert (origin / "stm__0" / "result.json").read_bytes() == before  # the origin is left as it was
