import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_vaenav import hardware
from torchrl_vaenav.evaluation import FlightRecord
from torchrl_vaenav.evaluation.records import records_to_json
from torchrl_vaenav.evaluation.study import (
    StudyWarning,
    collect_run,
    groups_of,
    layout_family,
    load_study,
    run_summary,
    split_name,
)

ROOT = Path(__file__).resolve().parents[2]
TRAIN = tuple(range(1, 10))
REARRANGED = (7, 5, 8, 9, 2, 1, 6, 4, 3)


def records(passed, layout=TRAIN, ends=False):
    return [
        FlightRecord(
            20_000 + i,
            layout,
            4.0 * p,
            p,
            -1 if p == 9 else layout[p],
            p % 2 == 1,
            10 * p,
            p == 9,
            *((0.1 * p, 1.0 + 0.2 * p) if ends else ()),
        )
        for i, p in enumerate(passed)
    ]


def fake_run(root, name, model, passed, *, hardware=None, updates=800, batch=128, ends=False, seconds=60.0):
    run = root / name
    (run / "eval").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"model": {"name": model}, "replay_buffer": {"batch_size": batch}}))
    summary = {"counters": {"frames": 1000, "td3_updates": updates, "vae_updates": 100, "train_seconds": seconds}}
    if hardware:
        summary["hardware"] = hardware
    (run / "summary.json").write_text(json.dumps(summary))
    for stem, layout in (("train", TRAIN), ("rearranged", REARRANGED)):
        (run / "eval" / f"{stem}.records.json").write_text(records_to_json({model: records(passed, layout, ends)}))
    scalars = run / "csv" / "scalars" / "train"
    scalars.mkdir(parents=True)
    for name_ in ("average_reward_of_20_flights", "average_distance_last_20_flights"):
        (scalars / f"{name_}.csv").write_text("".join(f"{s},{s / 100 + len(passed)}\n" for s in range(0, 1000, 100)))
    return run


@pytest.fixture
def report(monkeypatch):
    """recipes/report.py as a module (it is a script, not part of the package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("report_recipe", ROOT / "recipes" / "report.py")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "report_recipe", module)  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def run_report(*args) -> None:
    """``recipes/report.py`` with ``args``, which must succeed (without the repository's recipe runs unless
    ``args`` names ``--recipes``)."""
    recipes = () if "--recipes" in args else ("--recipes", "none")
    done = subprocess.run(
        [sys.executable, "recipes/report.py", *recipes, *args], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]


def test_split_name():
    assert split_name("stm_ou__2") == ("stm_ou", 2) and split_name("reference") == ("reference", None)
    with pytest.raises(ValueError, match="<group>__<seed>"):
        split_name("stm__x")


def test_collect_load_and_summaries(tmp_path):
    runs = tmp_path / "runs"
    fake_run(runs, "stm__0", "stm", [9, 9, 3, 1])
    fake_run(runs, "stm__1", "stm", [9, 2, 2, 0], hardware={"cpu": "X", "cpu_cores": 2, "cuda": None})
    for run in sorted(runs.iterdir()):
        collect_run(run, tmp_path / "study" / run.name)
    study = load_study(tmp_path / "study")
    assert [r.name for r in study] == ["stm__0", "stm__1"]
    assert (tmp_path / "study" / "stm__0" / "scalars" / "train").is_dir()
    # a run without a recorded machine gets this one's, marked as recorded at collection
    assert json.loads((tmp_path / "study" / "stm__0" / "summary.json").read_text())["hardware"]["note"]
    assert study[1].hardware == "2-core X, CPU only"
    assert (
        hardware.label({"cpu": "X", "cpu_cores": 2, "torch_threads": 1, "cuda": "H100"})
        == "2-core X, 1 torch thread, H100"
    )
    s = run_summary(study[0], "train")
    assert s["average_distance_m"] == pytest.approx(4.0 * (9 + 9 + 3 + 1) / 4)
    assert s["times_avoided"][:4] == [4, 3, 3, 2] and s["order"] == TRAIN
    assert run_summary(study[0], "random") is None
    assert list(groups_of(study)) == ["stm"]


def test_best_checkpoint_evaluations_are_kept_apart(tmp_path):
    runs = tmp_path / "runs"
    run = fake_run(runs, "stm__0", "stm", [3, 3, 1, 1])
    (run / "eval_best").mkdir()
    (run / "eval_best" / "train.records.json").write_text(records_to_json({"stm": records([9, 9, 9, 5])}))
    collect_run(run, tmp_path / "study" / run.name)
    (loaded,) = load_study(tmp_path / "study")
    assert sorted(loaded.evals) == ["best-train", "rearranged", "train"]
    assert run_summary(loaded, "train")["average_distance_m"] == pytest.approx(8.0)
    assert run_summary(loaded, "best-train")["average_distance_m"] == pytest.approx(32.0)
    assert layout_family("best-random-1001") == "best-random" and layout_family("random-1001") == "random"
    out = tmp_path / "results.md"
    run_report("--study", tmp_path / "study", "--out", out, "--img", tmp_path / "i")
    text = out.read_text()
    best = text.split("## Checkpoint selection: best.pt beside latest.pt")[1]
    assert "### Train corridor (Tables 5-8): best.pt" in best and "| stm | 1 | 32.0 |" in best
    assert "### Rearranged" not in best, "no best.pt evaluation on the rearranged corridor"


def test_report_recipe_end_to_end(tmp_path):
    runs = tmp_path / "runs"
    fake_run(runs, "stm__0", "stm", [9, 9, 3, 1], ends=True)
    (runs / "stm__0" / "eval" / "train.ends.png").write_bytes(b"png")
    fake_run(runs, "stm__1", "stm", [9, 2, 2, 0])
    fake_run(runs, "single__0", "single", [1, 1, 0, 0])
    fake_run(runs, "mobilenet__0", "mobilenet", [1, 0, 0, 0], updates=150, batch=32)
    (runs / "reference" / "eval").mkdir(parents=True)
    (runs / "reference" / "eval" / "train.records.json").write_text(records_to_json({"ref": records([9] * 4)}))
    study, out, img = tmp_path / "study", tmp_path / "results.md", tmp_path / "img"
    (study).mkdir()
    (study / "discussion.md").write_text("## Discussion\n\nHand-written.")
    run_report("--collect", runs, "--study", study, "--out", out, "--img", img, "-d0")
    text = out.read_text()
    assert "## Train corridor (Tables 5-8)" in text and "## Rearranged corridor" in text
    assert "| reference | - | 36.0 | 36.0 [36.0, 36.0] (1 seed; CI over flights) |" in text
    assert "| stm | 2 | 22.0, 13.0 |" in text and "| 22.6 m / 86.4% |" in text
    assert "missed by" in text and "the paper's order stm > single > mobilenet holds" in text
    # mobilenet's smaller budget is named beside the order, and in the budget table
    assert "Budgets differ (stm: 800 TD3 updates at batch 128; mobilenet: 150 TD3 updates at batch 32)" in text
    assert "| mobilenet | 1 | 1000 | 150 x 32 | 100 | 1.0 |" in text and "| stm | 2 | 1000 | 800 x 128 |" in text
    assert text.rstrip().endswith("Hand-written.")
    assert (img / "results_curves.png").is_file()
    # the flight-end figures: copied with the run, and drawn for the one group whose records keep end positions
    assert (study / "stm__0" / "eval" / "train.ends.png").read_bytes() == b"png"
    assert "## Where the failed flights end (train corridor)" in text and "(img/ends_stm.png)" in text
    assert (img / "ends_stm.png").is_file() and not (img / "ends_single.png").exists()
    # the paper-budget MobileNetV2 runs, once collected, are the ones the order ranks; the equal-compute ones
    # get a line of their own
    fake_run(runs, "mobilenet_paper_budget__0", "mobilenet", [9, 9, 9, 9], updates=7039, batch=32)
    # (killed before its last process recorded its training time)
    fake_run(runs, "mobilenet_equal_time__0", "mobilenet", [0, 0, 0, 1], updates=342, batch=32, seconds=0.0)
    # a recipe of scripts/confirm.sh gets its whole-corridor bars, each met or missed by how much
    fake_run(runs, "stm_paper__0", "stm", [9, 9, 9, 0])
    # a recipe trained with randomisation and flown on a held-out random corridor is held to that bar too
    shuffled = fake_run(runs, "stm_shuffled__0", "stm", [9, 9, 0, 0])
    (shuffled / "eval" / "random-1001.records.json").write_text(records_to_json({"stm": records([9, 3, 3, 3])}))
    # another model under a recipe: the paper's ordering, per recipe
    fake_run(runs, "continuous_paper__0", "continuous", [9, 9, 9, 9])
    # a recipe trained on random corridors alone is held to the best recipe's bars, the held-out one included (one
    # flight ends at O4: R_4 = 3 of 4)
    randomvae = fake_run(runs, "stm_randomvae__0", "stm", [2, 2, 2, 2])
    (randomvae / "eval" / "random-1001.records.json").write_text(records_to_json({"stm": records([9, 9, 9, 3])}))
    run_report("--collect", runs, "--study", study, "--out", out, "--img", img, "-d0")
    text = out.read_text()
    assert (
        "- Ordering under the paper recipe, Eq. 2 IQM on the train corridor: continuous (100.0%, 36.0 m, 1 seed(s)) > "
        "stm (97.2%, 27.0 m, 1 seed(s)); the paper's order stm > continuous does not hold (the bar asks for 3 seeds "
        "each)." in text
    )
    randomvae = next(line for line in text.splitlines() if line.startswith("- stm_randomvae (bars of the project's"))
    assert "1 seed(s); the bars ask for 3: train corridor Eq. 2 IQM 22.2% (bar 95.0%: missed by 72.8 " in randomvae
    assert (
        "held-out random corridors Eq. 2 IQM 97.2% over 1 seed(s), the bar asks for 3 (bar 80%, trained with "
        "randomisation: met), distance IQM 30.0 m." in randomvae
    )
    assert "Ordering by Eq. 2 IQM on the train corridor: mobilenet_paper_budget (100.0%) > stm" in text
    assert "the paper's order stm > single > mobilenet_paper_budget does not hold" in text
    assert "| mobilenet_equal_time__0 | mobilenet | 1000 | 342 x 32 | not recorded | not counted |" in text
    assert "| mobilenet_equal_time | 1 | 1000 | 342 x 32 | 100 | not recorded |" in text
    assert "| mobilenet__0 | mobilenet | 1000 | 150 x 32 | 1.0 min |" in text
    assert "- MobileNetV2 at the default stm run's compute (mobilenet_equal_time, 342 TD3 updates at batch 32)" in text
    paper = next(line for line in text.splitlines() if line.startswith("- stm_paper (bars of the paper protocol)"))
    assert "1 seed(s); the bars ask for 3: train corridor Eq. 2 IQM 97.2% (bar 86.4%: met)" in paper
    assert "distance IQM 27.0 m (bar 22.6 m: met); O9 passed in 3 of 4 test flights (bar: some: met)" in paper
    assert "rearranged corridor Eq. 2 IQM 97.2% (bar more than 70%: met)" in paper and "held-out" not in paper
    shuffled = next(line for line in text.splitlines() if line.startswith("- stm_shuffled (bars of the project's"))
    # Eq. 2 over the flights that reached each obstacle: 4 of 4 at O1-O3, then the one flight that went on
    assert "held-out random corridors Eq. 2 IQM 91.7% over 1 seed(s), the bar asks for 3 (bar 80%, trained " in shuffled
    assert "with randomisation: met), distance IQM 18.0 m" in shuffled
    missing = subprocess.run(
        [sys.executable, "recipes/report.py", "--study", tmp_path / "nothing"], cwd=ROOT, capture_output=True, text=True
    )
    assert missing.returncode == 2 and "no study directory" in missing.stderr


def half(path):
    """Cut a file in the middle, as a crash during a plain write leaves it."""
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        (lambda run: half(run / "summary.json"), "skipped run stm__1: summary.json is unreadable or not valid JSON"),
        (lambda run: (run / "summary.json").unlink(), "skipped run stm__1: summary.json is missing"),
        (lambda run: half(run / "config.json"), "skipped run stm__1: config.json is unreadable or not valid JSON"),
        (
            lambda run: half(run / "eval" / "train.records.json"),
            "skipped run stm__1: eval/train.records.json is not JSON",
        ),
        (
            lambda run: half(run / "scalars" / "train" / "average_reward_of_20_flights.csv"),
            "skipped run stm__1: a file under scalars/ is truncated or damaged",
        ),
        (lambda run: (run / "summary.json").write_text("[]"), "skipped run stm__1: summary.json holds a JSON list"),
    ],
)
def test_a_damaged_run_is_skipped_with_a_warning(tmp_path, damage, match):
    runs = tmp_path / "runs"
    for name in ("stm__0", "stm__1"):
        collect_run(fake_run(runs, name, "stm", [9, 9, 3, 1]), tmp_path / "study" / name)
    damage(tmp_path / "study" / "stm__1")
    skipped = []
    assert [r.name for r in load_study(tmp_path / "study", on_skip=skipped.append)] == ["stm__0"]
    assert len(skipped) == 1 and re.match(match, skipped[0]), skipped
    with pytest.warns(StudyWarning, match=match):
        load_study(tmp_path / "study")


def test_report_recipe_skips_damaged_runs(tmp_path):
    runs, study, out, img = tmp_path / "runs", tmp_path / "study", tmp_path / "results.md", tmp_path / "img"
    fake_run(runs, "stm__0", "stm", [9, 9, 3, 1])
    fake_run(runs, "stm__1", "stm", [9, 2, 2, 0])
    half(fake_run(runs, "stm__2", "stm", [1, 1, 1, 1]) / "summary.json")  # a run cut off while writing
    (runs / "stm__3").mkdir()  # a run just started: its configuration, no checkpoint yet
    (runs / "stm__3" / "config.json").write_text(json.dumps({"model": {"name": "stm"}}))
    stopped = fake_run(runs, "stm__4", "stm", [9, 9, 9, 9])  # stopped by a signal: resumable, not finished
    (stopped / "summary.json").write_text(
        json.dumps({**json.loads((stopped / "summary.json").read_text()), "interrupted": True})
    )

    def report(*extra):
        args = ["recipes/report.py", *extra, "--study", study, "--out", out, "--img", img, "-d0", "--recipes", "none"]
        done = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        return [line for line in done.stderr.splitlines() if line.startswith("warning:")]

    (warning,) = report("--collect", runs)
    assert warning.startswith(f"warning: skipped run stm__2 ({runs / 'stm__2'}): summary.json is unreadable")
    assert sorted(p.name for p in study.iterdir()) == ["stm__0", "stm__1"]
    half(study / "stm__1" / "eval" / "rearranged.records.json")  # a copy cut off while collecting
    (warning,) = report()
    assert warning.startswith("warning: skipped run stm__1: eval/rearranged.records.json is not JSON")
    assert "| stm | 1 | 22.0 |" in out.read_text()  # the report is made from the one intact run


def test_bar_verdicts_say_by_how_much_a_bar_is_missed(report):
    assert report._verdict(0.90, 0.95) == "missed by 5.0 points" and report._verdict(0.95, 0.95) == "met"
    assert report._verdict(28.2, 32.0, unit="m") == "missed by 3.8 m"
    assert (
        report._verdict(0.70, 0.70, strictly=True).startswith("missed")
        and report._verdict(0.71, 0.70, strictly=True) == "met"
    )


def test_report_gives_the_bars_over_the_first_three_seeds_beside_all_seeds(tmp_path):
    """With more seeds than the bars ask for, the IQM over every seed trims a collapsed one; the report keeps the
    bars' own count (the first three seeds) on a line of its own."""
    runs = tmp_path / "runs"
    for seed, passed in enumerate(([9] * 4, [3] * 4, [9] * 4, [9] * 4)):
        fake_run(runs, f"stm_papernear__{seed}", "stm", passed)
    out = tmp_path / "results.md"
    run_report("--collect", runs, "--study", tmp_path / "study", "--out", out, "--img", tmp_path / "img", "-d0")
    lines = [line for line in out.read_text().splitlines() if line.startswith("- stm_papernear")]
    assert len(lines) == 2, lines
    every, first = lines
    # four seeds: the 25% trimmed mean drops seed 1 (12.0 m) and one 36.0 m seed
    assert every.startswith("- stm_papernear (bars of the paper protocol), 4 seed(s): train corridor Eq. 2 IQM 100.0%")
    assert "distance IQM 36.0 m (bar 22.6 m: met)" in every
    # seeds 0-2: three seeds, nothing trimmed: (36 + 12 + 36) / 3 = 28.0 m
    assert first.startswith("- stm_papernear, seeds 0, 1, 2 of 4 (the bars' 3) (bars of the paper protocol), 3 seed(s)")
    assert "distance IQM 28.0 m (bar 22.6 m: met)" in first and "O9 passed in 8 of 12 test flights" in first


def test_a_selection_recipe_is_held_to_its_bars_with_best_pt(tmp_path):
    """stm_papernearsel's product is the checkpoint its periodic evaluation chose: its bars read eval_best/, the
    flights of best.pt, where the other recipes' bars read latest.pt's eval/."""
    runs = tmp_path / "runs"
    for seed in range(3):
        run = fake_run(runs, f"stm_papernearsel__{seed}", "stm", [3] * 4)  # latest.pt: stopped at O3
        (run / "eval_best").mkdir()
        for stem, layout in (("train", TRAIN), ("rearranged", REARRANGED)):
            flights = records_to_json({"stm": records([9] * 4, layout)})  # best.pt: every flight finishes
            (run / "eval_best" / f"{stem}.records.json").write_text(flights)
    out = tmp_path / "results.md"
    run_report("--collect", runs, "--study", tmp_path / "study", "--out", out, "--img", tmp_path / "img", "-d0")
    (line,) = [line for line in out.read_text().splitlines() if line.startswith("- stm_papernearsel")]
    assert line.startswith("- stm_papernearsel (bars of the paper protocol, held with best.pt), 3 seed(s): ")
    assert "train corridor Eq. 2 IQM 100.0% (bar 86.4%: met), distance IQM 36.0 m" in line
    assert "O9 passed in 12 of 12 test flights" in line and "rearranged corridor Eq. 2 IQM 100.0%" in line


def test_the_study_page_adds_the_recipe_runs_bars(tmp_path):
    """docs/results.md (TrainConfig's defaults) carries the whole-corridor bars of scripts/confirm.sh's runs,
    read from their own folder; the recipes' page itself does not repeat them, and a wrong folder is refused."""
    runs, recipes = tmp_path / "runs", tmp_path / "recipes"
    fake_run(runs, "stm__0", "stm", [9, 9, 3, 1])
    for seed in range(3):
        fake_run(recipes, f"stm_paper__{seed}", "stm", [9, 9, 9, 0])
    study, out, img = tmp_path / "study", tmp_path / "results.md", tmp_path / "img"
    run_report("--collect", runs, "--study", study, "--out", out, "--img", img, "-d0", "--recipes", recipes)
    text = out.read_text()
    assert "## The whole-corridor recipes" in text and "## The whole-corridor bars" not in text
    (line,) = [line for line in text.splitlines() if line.startswith("- stm_paper ")]
    assert line.startswith("- stm_paper (bars of the paper protocol), 3 seed(s): train corridor Eq. 2 IQM 97.2%")
    assert text.index("## The bars") < text.index("## The whole-corridor recipes") < text.index("## Train corridor")
    # the recipes' own page: its bars once, under its own heading
    page = tmp_path / "confirm.md"
    run_report("--study", recipes, "--out", page, "--img", img, "-d0", "--recipes", recipes)
    page_text = page.read_text()
    assert "## The whole-corridor recipes" not in page_text and page_text.count("- stm_paper (bars") == 1
    wrong = subprocess.run(
        [sys.executable, "recipes/report.py", "--study", study, "--out", out, "--recipes", tmp_path / "nothing"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert wrong.returncode == 2 and "--recipes: " in wrong.stderr and "is not a folder" in wrong.stderr


def test_the_paper_protocol_and_best_recipes_side_by_side(tmp_path):
    """The report sets the two headline recipes beside the paper's figures, with what each changes from the
    paper's method as its config.json records it, bookkeeping left out and an unknown option named as such."""
    runs = tmp_path / "runs"
    paper = fake_run(runs, "stm_papernearmir__0", "stm", [3] * 4)  # latest.pt: stopped at O3
    (paper / "eval_best").mkdir()
    for stem, layout in (("train", TRAIN), ("rearranged", REARRANGED)):
        (paper / "eval_best" / f"{stem}.records.json").write_text(records_to_json({"stm": records([9] * 4, layout)}))
    config = json.loads((paper / "config.json").read_text())
    config["optim"] = {"mirror": 0.5, "compile": True, "retired_option": 1}
    config["logger"] = {"backend": "csv"}
    (paper / "config.json").write_text(json.dumps(config))
    best = fake_run(runs, "stm_allnear__0", "stm", [9, 9, 9, 3])
    (best / "eval" / "random-1001.records.json").write_text(records_to_json({"stm": records([9, 9, 3, 3])}))
    config = json.loads((best / "config.json").read_text())
    config["env"] = {"layout": "random", "start_spread": 0.5}
    (best / "config.json").write_text(json.dumps(config))
    out = tmp_path / "confirm.md"
    run_report("--collect", runs, "--study", tmp_path / "study", "--out", out, "--img", tmp_path / "img", "-d0")
    text = out.read_text()
    section = text[text.index("## The two recipes side by side") :]
    header = "| | the paper (stm) | paper protocol: `stm_papernearmir` | project's best recipe: `stm_allnear` |"
    assert header in section
    # the paper protocol's recipe is read with best.pt (every flight finishes), the best recipe with latest.pt
    assert "| checkpoint | - | best.pt | latest.pt |" in section
    assert "| train corridor: flights that pass O9 | - | 4 of 4 | 3 of 4 |" in section
    assert "| train corridor: distance IQM | 22.6 m | 36.0 m | 30.0 m |" in section
    assert "| held-out random corridors: distance IQM | - | not flown | 24.0 m |" in section
    assert "    - `optim.mirror=0.5`: a share of each TD3 batch is the mirror image" in section
    assert "    - `optim.retired_option=1`: not an option of this checkout's TrainConfig" in section
    assert '    - `env.layout="random"`: training corridors other than' in section
    assert "    - `env.start_spread=0.5`: a share of the training flights" in section
    assert "optim.compile" not in section and "logger" not in section and "model.name" not in section


def test_every_confirm_recipe_has_its_bars_and_the_headline_recipes_exist(report):
    """Each recipe scripts/confirm.sh accepts is held to bars in the report (stm_<recipe> in RECIPE_BARS), and the
    two recipes the report sets side by side are among them."""
    script = (ROOT / "scripts" / "confirm.sh").read_text()
    (listed,) = re.findall(r'^recipes="([a-z|]+)"$', script, flags=re.MULTILINE)
    recipes = listed.split("|")
    assert {"paper", "papernearmir", "allnear", "allnearmir"} <= set(recipes)
    missing = [r for r in recipes if f"stm_{r}" not in report.RECIPE_BARS]
    assert not missing, f"scripts/confirm.sh recipes without bars in recipes/report.py: {missing}"
    assert {group for _, group in report.HEADLINE_RECIPES} <= {f"stm_{r}" for r in recipes}
