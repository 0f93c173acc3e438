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
    fake_run(runs, "mobilenet__1", "mobilenet", [1, 0, 0, 0], updates=140, batch=32)  # resumed: fewer updates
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
    # mobilenet's smaller budget is named beside the order, every run's, and in the budget table
    assert "Budgets differ (stm: 800 TD3 updates at batch 128; mobilenet: 140, 150 TD3 updates at batch 32)" in text
    assert "| mobilenet | 2 | 1000 | 140, 150 x 32 | 100 | 1.0 |" in text and "| stm | 2 | 1000 | 800 x 128 |" in text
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
    # a run of a curated recipe made before runs recorded their plan (stm_paper: frozen) gets its recipe's bars,
    # each met or missed by how much
    fake_run(runs, "stm_paper__0", "stm", [9, 9, 9, 0])
    # a retired recipe (trained with randomisation, flown on a held-out random corridor): figures, no bars
    shuffled = fake_run(runs, "stm_shuffled__0", "stm", [9, 9, 0, 0])
    (shuffled / "eval" / "random-1001.records.json").write_text(records_to_json({"stm": records([9, 3, 3, 3])}))
    # another model under a recipe: the paper's ordering, per recipe
    fake_run(runs, "continuous_paper__0", "continuous", [9, 9, 9, 9])
    run_report("--collect", runs, "--study", study, "--out", out, "--img", img, "-d0")
    text = out.read_text()
    assert (
        "- Ordering under the paper recipe, by Eq. 2 IQM on the train corridor: continuous (finish 100.0%, Eq. 2 "
        "100.0%, distance 36.0 m, 1 seed(s)) > stm (finish 75.0%, Eq. 2 97.2%, distance 27.0 m, 1 seed(s)); the "
        "paper's order stm > continuous does not hold (the bar asks for 3 seeds each)." in text
    )
    assert not [line for line in text.splitlines() if line.startswith("- stm_shuffled")], "a retired recipe: no bars"
    assert "Ordering by Eq. 2 IQM on the train corridor: mobilenet_paper_budget (100.0%, finish 100.0%) > stm" in text
    assert "the paper's order stm > single > mobilenet_paper_budget does not hold" in text
    assert "| mobilenet_equal_time__0 | mobilenet | 1000 | 342 x 32 | not recorded | not counted |" in text
    assert "| mobilenet_equal_time | 1 | 1000 | 342 x 32 | 100 | not recorded |" in text
    assert "| mobilenet__0 | mobilenet | 1000 | 150 x 32 | 1.0 min |" in text
    assert "- MobileNetV2 at the default stm run's compute (mobilenet_equal_time, 342 TD3 updates at batch 32)" in text
    paper = next(line for line in text.splitlines() if line.startswith("- frozen (runs `stm_paper`)"))
    assert (
        "latest.pt, IQM over seeds 0; the bars ask for 3: train corridor finish 75.0% (bar 80.0%: missed by 5.0"
        in paper
    )
    assert "Eq. 2 97.2% (bar 86.4%: met), distance 27.0 m (bar 22.6 m: met)" in paper
    assert "rearranged corridor finish 75.0%, Eq. 2 97.2% (bar 70.0%: met)" in paper and "held-out" not in paper
    assert "distance 27.0 m (each seed: Eq. 2 97.2%, bar 70.0%: met)" in paper
    assert paper.endswith("Bars met: 5 of 6.")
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


def test_report_gives_the_bars_over_the_first_three_seeds_beside_all_seeds(tmp_path):
    """With more seeds than the bars ask for, the IQM over every seed trims a collapsed one; the report keeps the
    bars' own count (the first three seeds) on a line of its own."""
    runs = tmp_path / "runs"
    for seed, passed in enumerate(([9] * 4, [3] * 4, [9] * 4, [9] * 4)):
        fake_run(runs, f"stm_paper__{seed}", "stm", passed)
    out = tmp_path / "results.md"
    run_report("--collect", runs, "--study", tmp_path / "study", "--out", out, "--img", tmp_path / "img", "-d0")
    text = out.read_text().splitlines()
    i = next(i for i, line in enumerate(text) if line.startswith("- frozen (runs `stm_paper`)"))
    first, every = text[i], text[i + 1]
    # seeds 0-2: three seeds, nothing trimmed: (36 + 12 + 36) / 3 = 28.0 m; two of three finish every flight
    assert first.startswith(
        "- frozen (runs `stm_paper`), latest.pt, IQM over seeds 0, 1, 2: train corridor finish 66.7%"
    )
    assert "distance 28.0 m (bar 22.6 m: met)" in first
    # four seeds: the 25% trimmed mean drops seed 1 (12.0 m) and one 36.0 m seed
    assert every.startswith("    - over all 4 seeds: train corridor finish 100.0%, Eq. 2 100.0%, distance 36.0 m")


def test_a_selection_recipe_is_held_to_its_bars_with_best_pt(tmp_path):
    """papernearmir's plan names best.pt, the checkpoint its periodic evaluation chose: its bars read eval_best/, the
    flights of best.pt, where frozen's bars read latest.pt's eval/."""
    runs = tmp_path / "runs"
    for seed in range(3):
        run = fake_run(runs, f"stm_papernearmir__{seed}", "stm", [3] * 4)  # latest.pt: stopped at O3
        (run / "eval_best").mkdir()
        for stem, layout in (("train", TRAIN), ("rearranged", REARRANGED)):
            flights = records_to_json({"stm": records([9] * 4, layout)})  # best.pt: every flight finishes
            (run / "eval_best" / f"{stem}.records.json").write_text(flights)
    out = tmp_path / "results.md"
    run_report("--collect", runs, "--study", tmp_path / "study", "--out", out, "--img", tmp_path / "img", "-d0")
    # the bars' line (the side-by-side notes start "- papernearmir (runs `stm_papernearmir`): ")
    (line,) = [
        line for line in out.read_text().splitlines() if line.startswith("- papernearmir (runs `stm_papernearmir`),")
    ]
    assert line.startswith("- papernearmir (runs `stm_papernearmir`), best.pt, IQM over seeds 0, 1, 2: ")
    assert "train corridor finish 100.0% (bar 80.0%: met), Eq. 2 100.0% (bar 86.4%: met), distance 36.0 m" in line
    assert "rearranged corridor finish 100.0%, Eq. 2 100.0% (bar 70.0%: met)" in line
    assert "(each seed: Eq. 2 100.0%, 100.0%, 100.0%, bar 86.4%: met)" in line
    assert line.endswith("Bars met: 6 of 6.")


def test_the_study_page_adds_the_recipe_runs_bars(tmp_path):
    """docs/results.md (TrainConfig's defaults) carries the bars of the curated recipes' runs,
    read from their own folder; the recipes' page itself does not repeat them, and a wrong folder is refused."""
    runs, recipes = tmp_path / "runs", tmp_path / "recipes"
    fake_run(runs, "stm__0", "stm", [9, 9, 3, 1])
    for seed in range(3):
        fake_run(recipes, f"stm_paper__{seed}", "stm", [9, 9, 9, 0])
    study, out, img = tmp_path / "study", tmp_path / "results.md", tmp_path / "img"
    run_report("--collect", runs, "--study", study, "--out", out, "--img", img, "-d0", "--recipes", recipes)
    text = out.read_text()
    assert "## The whole-corridor recipes" in text and "## The recipes' bars" not in text
    (line,) = [line for line in text.splitlines() if line.startswith("- frozen (runs `stm_paper`),")]
    assert line.startswith(
        "- frozen (runs `stm_paper`), latest.pt, IQM over seeds 0, 1, 2: train corridor finish 75.0%"
    )
    assert text.index("## The bars") < text.index("## The whole-corridor recipes") < text.index("## Train corridor")
    # the recipes' own page: its bars once, under its own heading
    page = tmp_path / "confirm.md"
    run_report("--study", recipes, "--out", page, "--img", img, "-d0", "--recipes", recipes)
    page_text = page.read_text()
    assert "## The whole-corridor recipes" not in page_text and page_text.count("- frozen (runs `stm_paper`),") == 1
    assert "## Retired recipes" not in page_text, "every recipe of this page is curated"
    wrong = subprocess.run(
        [sys.executable, "recipes/report.py", "--study", study, "--out", out, "--recipes", tmp_path / "nothing"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert wrong.returncode == 2 and "--recipes: " in wrong.stderr and "is not a folder" in wrong.stderr


def test_the_curated_recipes_side_by_side(tmp_path):
    """The report sets the curated recipes beside the paper's figures, each with the checkpoint its plan names, the
    finish share beside Eq. 2 and distance, and its departures as its plan states them."""
    runs = tmp_path / "runs"
    paper = fake_run(runs, "stm_papernearmir__0", "stm", [3] * 4)  # latest.pt: stopped at O3
    (paper / "eval_best").mkdir()
    for stem, layout in (("train", TRAIN), ("rearranged", REARRANGED)):
        (paper / "eval_best" / f"{stem}.records.json").write_text(records_to_json({"stm": records([9] * 4, layout)}))
    best = fake_run(runs, "stm_allnearmir__0", "stm", [0] * 4)  # latest.pt: never passes O1
    (best / "eval_best").mkdir()
    for stem, layout, passed in (("train", TRAIN, [9, 9, 9, 3]), ("random-1001", TRAIN, [9, 9, 3, 3])):
        (best / "eval_best" / f"{stem}.records.json").write_text(records_to_json({"stm": records(passed, layout)}))
    out = tmp_path / "confirm.md"
    run_report("--collect", runs, "--study", tmp_path / "study", "--out", out, "--img", tmp_path / "img", "-d0")
    text = out.read_text()
    section = text[text.index("## The recipes side by side") :]
    assert "| | the paper (stm) | papernearmir | allnearmir |" in section
    assert "| checkpoint | - | best.pt | best.pt |" in section
    assert "| train corridor: finish IQM | - | 100.0% [100.0, 100.0] | 75.0% [75.0, 75.0] |" in section
    assert "| train corridor: distance IQM | 22.6 m | 36.0 m | 30.0 m |" in section
    assert "| held-out random corridors: distance IQM | - | not flown | 24.0 m |" in section
    assert "| rearranged corridor: Eq. 2 IQM | about 70% | 100.0% [100.0, 100.0] | not flown |" in section
    assert "- papernearmir (runs `stm_papernearmir`): finish as a truncation; frozen VAE of the depth within" in section
