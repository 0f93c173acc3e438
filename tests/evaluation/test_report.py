"""The report's bars as data (torchrl_vaenav.evaluation.report_bars) and the mean over corridors it shares with the
periodic evaluation."""

import json
from pathlib import Path

import pytest
from omegaconf import OmegaConf
from test_study import REARRANGED, TRAIN, fake_run, records

from torchrl_vaenav.evaluation import report
from torchrl_vaenav.evaluation import report_bars as rb
from torchrl_vaenav.evaluation.metrics import mean_over_corridors, summarise
from torchrl_vaenav.evaluation.records import records_to_json
from torchrl_vaenav.evaluation.study import collect_run, groups_of, load_study, run_summary, summary_table
from torchrl_vaenav.plan_config import PlanConfig

ROOT = Path(__file__).resolve().parents[2]


def test_mean_over_corridors_averages_shares_and_sums_counts():
    a = summarise(records([9, 9, 0, 0]), 9)  # half finish, 2 side collisions (p=9 is odd)
    b = summarise(records([9, 1]), 9)  # half finish, 2 side collisions
    m = mean_over_corridors([a, b])
    assert m["success_rate"] == pytest.approx(0.5) and m["flights"] == 6 and m["side_collisions"] == 4
    assert m["average_distance_m"] == pytest.approx((18.0 + 20.0) / 2)
    with pytest.raises(ValueError, match="at least one corridor"):
        mean_over_corridors([])


def test_the_report_and_the_periodic_evaluation_count_side_collisions_alike(tmp_path):
    """study.run_summary over random-<N> corridors is mean_over_corridors of them: side collisions summed with the
    flights (it averaged them while the periodic evaluation summed them)."""
    run = fake_run(tmp_path / "runs", "stm__0", "stm", [9, 9, 3, 1])
    for seed, passed in ((1001, [9, 9, 3, 1]), (1002, [1, 1, 1, 0])):
        (run / "eval" / f"random-{seed}.records.json").write_text(records_to_json({"stm": records(passed)}))
    collect_run(run, tmp_path / "study" / "stm__0")
    (loaded,) = load_study(tmp_path / "study")
    parts = [summarise(loaded.evals[s], 9) for s in ("random-1001", "random-1002")]
    pooled = run_summary(loaded, "random")
    assert pooled["side_collisions"] == sum(p["side_collisions"] for p in parts) == 7
    assert {k: pooled[k] for k in mean_over_corridors(parts)} == mean_over_corridors(parts)


def test_a_recipe_plan_inherits_its_parents_plan():
    frozen, mir = rb.recipe_plan("frozen"), rb.recipe_plan("papernearmir")
    assert frozen.checkpoint == "latest" and "train.finish >= 0.8" in frozen.bars
    assert mir.recipe == "papernearmir" and mir.checkpoint == "best" and mir.bars == frozen.bars
    assert rb.recipe_plan("paper") == PlanConfig(
        **OmegaConf.to_container(OmegaConf.load(rb.recipe_folder() / "paper.yaml").plan)
    )
    with pytest.raises(FileNotFoundError, match="the recipes: .*'spread'"):
        rb.recipe_plan("nosuch")


def test_every_legacy_group_names_a_curated_recipe():
    assert set(rb.LEGACY_RECIPES.values()) <= {p.stem for p in rb.recipe_folder().glob("*.yaml")}


def _plan_run(root, name, passed, *, plan):
    run = fake_run(root, name, "stm", passed)
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "plan": plan}))
    return run


def test_a_run_is_held_to_the_bars_its_config_records(tmp_path):
    plan = {
        "recipe": "mine",
        "checkpoint": "best",
        "bars": ["train.finish >= 0.75", "train.eq2 >= 0.9", "rearranged.distance >= 30", "every train.finish >= 0.6"],
        "seeds": 2,
        "departures": ["a lever"],
    }
    for seed, passed in enumerate(([9, 9, 9, 0], [9, 9, 0, 0], [9, 9, 9, 9])):
        run = _plan_run(tmp_path / "runs", f"mine__{seed}", [0] * 4, plan=plan)  # latest.pt never finishes
        (run / "eval_best").mkdir()
        for stem, layout in (("train", TRAIN), ("rearranged", REARRANGED)):
            (run / "eval_best" / f"{stem}.records.json").write_text(records_to_json({"stm": records(passed, layout)}))
        collect_run(run, tmp_path / "study" / run.name)
    groups = groups_of(load_study(tmp_path / "study"))
    plans = rb.group_plans(groups)
    assert plans["mine"].checkpoint == "best" and plans["mine"].seeds == 2
    line, every, split = rb.recipe_lines("mine", groups["mine"], plans["mine"])
    assert split.startswith("    - split: best.pt chosen on the training layout (train), ? flights each from seeds ?;")
    # seeds 0 and 1 (the plan's 2): finish 75% and 50%, IQM of two = their mean 62.5%
    assert line.startswith("- mine, best.pt, IQM over seeds 0, 1: train corridor finish 62.5% (bar 75.0%: missed by")
    assert (
        "rearranged corridor finish 62.5%, Eq. 2 " in line and "distance 22.5 m (bar 30.0 m: missed by 7.5 m)" in line
    )
    # the bar every seed must meet is judged by the least of the plan's seeds (50%), not by their IQM
    assert "(each seed: finish 75.0%, 50.0%, bar 60.0%: missed by 10.0 points)" in line
    assert line.endswith("Bars met: 1 of 4.") and every.startswith("    - over all 3 seeds: train corridor finish")
    assert rb.side_by_side(groups, plans)[4] == (
        "- mine (runs `mine`): a lever; what its runs set beyond the recipe is unknown (recipe mine is not in "
        "recipes/config/recipe/)."
    )


def test_a_legacy_run_is_held_to_its_curated_recipes_bars_and_a_retired_one_to_none(tmp_path):
    for seed in range(3):
        fake_run(tmp_path / "runs", f"stm_paper__{seed}", "stm", [9, 9, 9, 0])
    run = fake_run(tmp_path / "runs", "stm_papernear__0", "stm", [9, 3, 3, 3])
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "vae": {"train": False}, "optim": {"compile": True}}))
    for run in sorted((tmp_path / "runs").iterdir()):
        collect_run(run, tmp_path / "study" / run.name)
    groups = groups_of(load_study(tmp_path / "study"))
    plans = rb.group_plans(groups)
    assert list(plans) == ["stm_paper"] and plans["stm_paper"] == rb.recipe_plan("frozen")
    line, split = rb.recipe_lines("stm_paper", groups["stm_paper"], plans["stm_paper"])
    assert split == (
        "    - split: latest.pt, the run's end (no checkpoint chosen); tests, which chose no checkpoint: train, "
        "rearranged."
    )
    assert line.startswith(
        "- frozen (runs `stm_paper`), latest.pt, IQM over seeds 0, 1, 2: train corridor finish 75.0%"
    )
    assert "Eq. 2 97.2% (bar 86.4%: met)" in line and "finish 75.0% (bar 80.0%: missed by 5.0 points)" in line
    history = rb.history_table(groups, plans)
    (row,) = [r for r in history if r.startswith("| stm_papernear |")]
    assert "`vae.train=false`" in row and "optim.compile" not in row and "bar" not in row
    assert "| 25.0% / " in row  # one flight of four finishes
    assert "- `vae.train`: the VAE is frozen during RL (the paper trains it alongside the agent)" in history


def test_every_table_gives_the_finish_share_beside_eq2(tmp_path):
    collect_run(fake_run(tmp_path / "runs", "stm__0", "stm", [9, 9, 3, 1]), tmp_path / "study" / "stm__0")
    groups = groups_of(load_study(tmp_path / "study"))
    header, _, row = summary_table(groups, "train")
    assert "| Eq. 2 mean [95% CI] | finish per seed | finish IQM [95% CI] |" in header
    assert "| 50.0% | 50.0% [" in row and "(1 seed; CI over flights)" in row


def test_verdicts_say_by_how_much_a_bar_is_missed():
    assert rb.verdict(0.90, 0.95, "eq2") == "missed by 5.0 points" and rb.verdict(0.95, 0.95, "finish") == "met"
    assert rb.verdict(28.2, 32.0, "distance") == "missed by 3.8 m"


def test_a_plan_s_test_sets_are_reported_apart_each_pooled_with_the_split(tmp_path):
    """A plan that splits its random corridors into a development set and a fresh test set: each set pooled (the
    mean over its corridors), with finish, Eq. 2 and distance side by side, and what chose best.pt."""
    plan = {
        "recipe": "val",
        "checkpoint": "best",
        "corridors": ["train", "random-1001..1002", "random-5001..5002"],
        "flights": {"random-5001..5002": 2},
        "sets": {"dev": ["random-1001..1002"], "fresh": ["random-5001..5002"]},
        "bars": ["train.finish >= 0.5", "dev.finish >= 0.5", "fresh.finish >= 0.8", "fresh.distance >= 34"],
        "seeds": 1,
    }
    run = _plan_run(tmp_path / "runs", "val__0", [9, 9, 9, 9], plan=plan)
    config = json.loads((run / "config.json").read_text())
    config["eval"] = {"layouts": ["random-3001..3020"], "flights": 2, "seed": 10000}
    (run / "config.json").write_text(json.dumps(config))
    (run / "eval_best").mkdir()
    passed = {"train": [9, 9, 9, 9], "random-1001": [9, 9, 0, 0], "random-1002": [9, 9, 9, 9]}
    passed |= {"random-5001": [9, 0], "random-5002": [0, 0]}
    for stem, flights in passed.items():
        (run / "eval_best" / f"{stem}.records.json").write_text(records_to_json({"stm": records(flights)}))
    collect_run(run, tmp_path / "study" / run.name)
    groups = groups_of(load_study(tmp_path / "study"))
    plans = rb.group_plans(groups)
    line, split = rb.recipe_lines("val", groups["val"], plans["val"])
    # dev: (50% + 100%) / 2 = 75% finish; fresh: (50% + 0%) / 2 = 25%; the random-<N> pool is left out (split in sets)
    assert "; dev set (random-1001..1002) finish 75.0% (bar 50.0%: met), Eq. 2 " in line
    assert "; fresh set (random-5001..5002) finish 25.0% (bar 80.0%: missed by 55.0 points), Eq. 2 " in line
    assert "held-out random corridors" not in line and line.endswith("Bars met: 2 of 4.")
    assert split == (
        "    - split: best.pt chosen on random-3001..3020, 2 flights each from seeds 10000; tests, which chose no "
        "checkpoint: train, random-1001..1002, random-5001..5002 (2 flights each); set dev: random-1001..1002; set "
        "fresh: random-5001..5002; random-1001, random-1002 also chose recipes before issue 42 (a development set)."
    )
    groups["val"][0].config["eval"]["select"] = "finish"  # best.pt chosen by the finish share: the line says so
    chose = "    - split: best.pt chosen by the finish share (eval.select=finish) on random-3001..3020, 2 flights each"
    assert rb.split_line(groups["val"], plans["val"]).startswith(chose)
    table = rb.side_by_side(groups, plans)
    assert "100 test flights per corridor (or as many as a plan's `plan.flights` gives)" in table[2]
    (row,) = [r for r in table if r.startswith("| fresh set: finish IQM |")]
    assert "25.0%" in row
    (pooled,) = [r for r in table if r.startswith("| held-out random corridors: finish IQM |")]
    assert pooled.endswith("| - |")
    summary = run_summary(groups["val"][0], "best-fresh")
    assert summary["flights"] == 4 and summary["corridors"] == 2
    page = report._family_sections(groups)
    assert "### Test set fresh: random-5001..5002 (pooled; beyond the paper): best.pt" in page
    assert "### Test set dev: random-1001..1002 (pooled; beyond the paper): best.pt" in page


def test_option_diff_names_what_a_run_set_beyond_its_recipe():
    recipe = {
        "eval": {"flights": 2, "select": "eq2"},
        "vae": {"init": "/a/checkout/recipes/vae/bothnear4.pt"},
        "logger": {"mode": "offline"},
        "replay_buffer": {"keep_last_dump": False, "batch_size": 128},
    }
    run = {
        "eval": {"flights": 5, "select": "eq2"},
        "vae": {"init": "/another/clone/recipes/vae/bothnear4.pt"},  # the recipe's VAE in another checkout
        "logger": {"mode": "disabled"},  # names, logs: not what the run learns
        "replay_buffer": {"keep_last_dump": True, "batch_size": 128},  # keeps a file: not what the run learns
        "optim": {"mirror": 0.5},  # a key the recipe lacks
    }
    assert rb.option_diff(run, recipe) == [("eval.flights", 5), ("optim.mirror", 0.5)]
    run["vae"]["init"] = "/another/clone/recipes/vae/near4.pt"
    assert ("vae.init", "/another/clone/recipes/vae/near4.pt") in rb.option_diff(run, recipe)
    run["vae"]["init"] = "/elsewhere/vae/bothnear4.pt"  # the same name outside a checkout's recipes/vae: another file
    assert ("vae.init", "/elsewhere/vae/bothnear4.pt") in rb.option_diff(run, recipe)


def test_the_bars_name_a_run_s_command_line_overrides_against_its_composed_recipe(tmp_path):
    """Two groups of one recipe differ by what their study's command line set; the report says what, from each run's
    config.json against the recipe as this checkout composes it (one Hydra composition of recipes/train.py)."""
    composed = rb._composed("paper", "stm")
    assert isinstance(composed, dict), composed
    plan = rb.recipe_plan("paper")
    for group, seeds in (("stm_paper", {0: {}, 1: {}}), ("stm_paper_sel", {0: {"select": "finish"}, 1: {}})):
        for seed, eval_changes in seeds.items():
            run = fake_run(tmp_path / "runs", f"{group}__{seed}", "stm", [9, 9, 9, 0])
            config = {k: dict(v) for k, v in composed.items() if isinstance(v, dict)}
            config["eval"] |= eval_changes
            config["seed"] = seed
            config["plan"] = dict(vars(plan))
            (run / "config.json").write_text(json.dumps(config))
            collect_run(run, tmp_path / "study" / run.name)
    groups = groups_of(load_study(tmp_path / "study"))
    plans = rb.group_plans(groups)
    assert rb.overrides_text(groups["stm_paper"], plans["stm_paper"]) == ""
    assert rb.overrides_text(groups["stm_paper_sel"], plans["stm_paper_sel"]) == (
        '; beyond the recipe: seed 0: `eval.select="finish"`; seed 1: nothing'
    )
    line = rb.recipe_lines("stm_paper_sel", groups["stm_paper_sel"], plans["stm_paper_sel"])[0]
    assert line.startswith('- paper (runs `stm_paper_sel`; beyond the recipe: seed 0: `eval.select="finish"`; seed 1')
    plain = rb.recipe_lines("stm_paper", groups["stm_paper"], plans["stm_paper"])[0]
    assert plain.startswith("- paper (runs `stm_paper`), latest.pt,")
    notes = [n for n in rb.side_by_side(groups, plans) if n.startswith("- paper (runs")]
    assert notes[0] == "- paper (runs `stm_paper`): none (the paper's method)."
    assert notes[1].endswith('; beyond the recipe: seed 0: `eval.select="finish"`; seed 1: nothing.')


def test_the_check_corridors_are_reported_under_the_bars_and_hold_none(tmp_path):
    """plan.check's flights (check/) are collected and given per recipe as a validation-side line: each corridor
    counts once, the IQM over the seeds that flew them all, and no bar reads them."""
    plan = {
        "recipe": "val",
        "checkpoint": "best",
        "corridors": ["train"],
        "bars": ["train.finish >= 0.9"],
        "check": ["random-3021..3022"],
        "check_flights": 2,
    }
    check = [{"random-3021": [9, 9], "random-3022": [0, 0]}, {"random-3021": [9, 0], "random-3022": [9, 9]}, {}]
    for seed, flights in enumerate(check):
        run = _plan_run(tmp_path / "runs", f"val__{seed}", [0] * 4, plan=plan)
        (run / "eval_best").mkdir()
        (run / "eval_best" / "train.records.json").write_text(records_to_json({"stm": records([9, 9, 9, 9])}))
        for stem, passed in flights.items():
            (run / "check").mkdir(exist_ok=True)
            (run / "check" / f"{stem}.records.json").write_text(records_to_json({"stm": records(passed)}))
        collect_run(run, tmp_path / "study" / run.name)
    groups = groups_of(load_study(tmp_path / "study"))
    assert sorted(groups["val"][0].checks) == ["random-3021", "random-3022"] and not groups["val"][2].checks
    assert all(not stem.endswith(("3021", "3022")) for run in groups["val"] for stem in run.evals)
    plans = rb.group_plans(groups)
    line, check_line, split = rb.recipe_lines("val", groups["val"], plans["val"])
    assert line.endswith("Bars met: 1 of 1.") and split.startswith("    - split: ")
    # seed 0: (100% + 0%) / 2 = 50%; seed 1: (50% + 100%) / 2 = 75%; IQM of the two = 62.5%
    assert check_line.startswith(
        "    - check, validation-side (random-3021, random-3022, 2 corridors, 2 flights each; chose no checkpoint, "
        "holds no bar): finish 62.5%, Eq. 2 "
    )
    assert check_line.endswith(
        "IQM over 2 seed(s) (finish per seed 0: 50.0%, 1: 75.0%); seed(s) 2 not flown on them."
    ), check_line
    with pytest.raises(ValueError, match="plan.bars .corridor family or set."):
        rb.config_plan({"plan": {**plan, "bars": ["check.finish >= 0.5"]}})
    (row,) = [r for r in rb.side_by_side(groups, plans) if r.startswith(f"| {rb.CHECK_ROW} |")]
    assert row.startswith(f"| {rb.CHECK_ROW} | - | 62.5% ") and row.endswith(" (2 seeds) |"), row
    groups["val"] = [run for run in groups["val"] if not run.checks]  # no run flew them: no row
    assert not any(r.startswith(f"| {rb.CHECK_ROW} |") for r in rb.side_by_side(groups, plans))
