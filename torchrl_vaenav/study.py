"""The study driver: a recipe's runs over models and seeds, trained or resumed, then flown as its plan says.

    python -m torchrl_vaenav study recipe=spread seeds=0,1,2              # 3 runs, two at a time, one thread each
    python -m torchrl_vaenav study recipe=paper models=stm,continuous,single seeds=0,1,2
    python -m torchrl_vaenav study recipe=spread seeds=0 preset=quick     # other words: Hydra overrides of each run
    python -m torchrl_vaenav study recipe=spread seeds=0,1 --dry-run     # print the command, run nothing

Each run is one job of a Hydra multirun of ``recipes/train.py`` (the joblib launcher: ``lanes`` jobs at once, each
with one torch thread), with ``resume=true``: a finished run (``result.json``) is not trained again, an interrupted
one continues from its ``latest.pt``, and every run then flies the test and check flights its plan lacks
(:func:`torchrl_vaenav.evaluation.plan.fly_plan` and ``fly_check``, the functions ``train()`` ends with). Runs land in
``<root>/<recipe>[__<overrides>]/<model>__<seed>``; the jobs' output goes to ``<that folder>/study.log``. A failed
run does not stop the others: the driver names each at the end (with its ``error.txt``) and exits with status 1.
``python -m torchrl_vaenav report --collect <root>/<recipe> ...`` reports them.

``extend=<study folder>`` starts each run this study's folder lacks from a copy of that folder's run of the same
model and seed, without its test flights (``result.json``, ``eval/``, ``eval_best/``, ``check/``): with a larger
``collector.total_frames`` the copies continue from their ``latest.pt`` (and the replay buffer dump that
``replay_buffer.keep_last_dump=true`` kept) instead of starting over, and the originals stay as they were. A
resumed run refuses a configuration that changes what it learns (only the budget, ``eval``, ``plan`` and the keys
that change no learning may differ).

    python -m torchrl_vaenav study recipe=allnearmir_val seeds=0,1 collector.total_frames=60000 \
        extend=runs/study/allnearmir_val__replay_buffer.keep_last_dump-true
"""

from __future__ import annotations

import functools
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tqdm.auto import tqdm

OPTIONS = {
    "recipe": "the recipe (recipes/config/recipe/<name>.yaml), required",
    "seeds": "comma-separated seeds (default 0,1,2)",
    "models": "comma-separated models (default: the recipe's, stm)",
    "lanes": "runs at once, one torch thread each (default 2, the 2-core machine's cores)",
    "root": "where the recipe's folder goes (default runs/study)",
    "extend": "a study folder whose runs this study's missing ones start from (copied without test flights)",
}
ERROR_FILE = "error.txt"  # recipes/train.py writes a failed multirun job's one line there
POLL_S = 5.0
# what an extended run leaves behind of its origin: the marks of a finished run and its test flights
NOT_EXTENDED = ("result.json", "final_eval.json", "summary.json", ERROR_FILE, "eval", "eval_best", "check", "hydra")


@dataclass(frozen=True)
class Study:
    recipe: str
    seeds: tuple[int, ...]
    models: tuple[str, ...] | None
    lanes: int
    root: Path
    overrides: tuple[str, ...]
    extend: Path | None = None  # a study folder whose runs the missing ones of this study start from

    @property
    def folder(self) -> Path:
        """``<root>/<recipe>``, with the extra overrides appended when there are any: ``spread__preset-quick``
        (one path component; characters other than letters, digits, ``.``, ``_`` and ``-`` become ``_``)."""
        if not self.overrides:
            return self.root / self.recipe
        suffix = "__".join(re.sub(r"[^A-Za-z0-9._-]", "_", o.replace("=", "-")) for o in sorted(self.overrides))
        return self.root / f"{self.recipe}__{suffix}"

    def run_dirs(self, recipe_model: str) -> list[Path]:
        """The run folders, one per model and seed; ``recipe_model`` is the model when ``models`` is not given."""
        return [self.folder / f"{model}__{seed}" for model in self.models or (recipe_model,) for seed in self.seeds]


def usage() -> str:
    width = max(map(len, OPTIONS))
    lines = [f"  {name + '=':<{width + 1}}  {text}" for name, text in OPTIONS.items()]
    return (
        "usage: python -m torchrl_vaenav study recipe=<name> [seeds=0,1,2] [models=stm] [lanes=2] [root=runs/study]"
        " [extend=<study folder>] [--dry-run] [<train override> ...]\n\n"
        + (__doc__ or "")
        + "\noptions:\n"
        + "\n".join(lines)
        + "\n  --dry-run  print the multirun command and the run folders; run nothing\n"
    )


def _ints(name: str, text: str) -> tuple[int, ...]:
    parts = text.split(",")
    if not text or not all(re.fullmatch(r"\d+", p) for p in parts):
        raise ValueError(f"{name}= takes comma-separated non-negative integers such as 0,1,2, got {text!r}")
    if len(set(parts)) != len(parts):
        raise ValueError(f"{name}= names a seed twice: {text!r}")
    return tuple(int(p) for p in parts)


def parse(argv: list[str]) -> tuple[Study, bool]:
    """The driver's words (``recipe=``, ``seeds=``, ...) and the overrides passed on to every run.

    Raises:
        ValueError: a missing recipe, a malformed value, or an override the driver sets itself.
    """
    known, overrides, dry = {}, [], False
    for word in argv:
        key = word.split("=", 1)[0]
        if word == "--dry-run":
            dry = True
        elif key in OPTIONS and "=" in word:
            known[key] = word.split("=", 1)[1]
        elif key in ("seed", "model", "output_dir", "resume", "hydra/launcher") or word.startswith("-"):
            raise ValueError(
                f"{word!r}: the study sets {key} itself; use seeds=..., models=... (accepted words: "
                f"{', '.join(f'{k}=' for k in OPTIONS)}, --dry-run, and Hydra overrides of recipes/train.py)"
            )
        else:
            overrides.append(word)
    if not known.get("recipe"):
        raise ValueError("recipe=<name> is required (recipes/config/recipe/<name>.yaml)")
    if not re.fullmatch(r"[A-Za-z0-9_-]+", known["recipe"]):
        raise ValueError(f"recipe= takes a recipe's name (letters, digits, _ and -), got {known['recipe']!r}")
    models = None
    if "models" in known:
        models = tuple(known["models"].split(","))
        if not all(re.fullmatch(r"[a-z0-9_]+", m) for m in models):
            raise ValueError(f"models= takes comma-separated model names such as stm,single, got {known['models']!r}")
    lanes = _ints("lanes", known.get("lanes", "2"))
    if len(lanes) != 1 or lanes[0] < 1:
        raise ValueError(f"lanes= takes one positive integer, got {known.get('lanes')!r}")
    study = Study(
        recipe=known["recipe"],
        seeds=_ints("seeds", known.get("seeds", "0,1,2")),
        models=models,
        lanes=lanes[0],
        root=Path(known.get("root", "runs/study")),
        overrides=tuple(overrides),
        extend=Path(known["extend"]) if known.get("extend") else None,
    )
    if study.extend is not None and study.extend.resolve() == study.folder.resolve():
        raise ValueError(
            f"extend= names this study's own folder, {study.folder}; give the folder of the runs to extend"
        )
    return study, dry


def extension_sources(study: Study, runs: list[Path]) -> dict[Path, Path]:
    """``{run: its origin}`` for each run folder of ``runs`` that ``study.extend`` is to start (one this study
    has no ``latest.pt`` in yet; a run copied before resumes where it is).

    Raises:
        FileNotFoundError: ``study.extend`` is not a folder, or lacks the ``latest.pt`` of a run to start.
    """
    if study.extend is None:
        return {}
    if not study.extend.is_dir():
        raise FileNotFoundError(f"extend={study.extend}: no such study folder")
    todo = {run: study.extend / run.name for run in runs if not (run / "latest.pt").is_file()}
    missing = [str(origin) for origin in todo.values() if not (origin / "latest.pt").is_file()]
    if missing:
        raise FileNotFoundError(
            f"extend={study.extend} has no run to start from for {', '.join(missing)} (no latest.pt): extend= takes "
            "the folder of a study of the same recipe, models and seeds"
        )
    return todo


def _not_extended(origin: Path, folder: str, names: list[str]) -> list[str]:
    """``copytree``'s ignore: :data:`NOT_EXTENDED` in the run folder itself only (``csv/scalars/eval/`` is a log
    the extended run appends to)."""
    return [n for n in names if n in NOT_EXTENDED] if Path(folder) == origin else []


def start_extensions(sources: dict[Path, Path]) -> None:
    """Copy each origin run into its new folder, without :data:`NOT_EXTENDED` (a run copied before is replaced:
    it had no ``latest.pt``); say where a copy has no replay buffer dump to continue with."""
    for run, origin in sources.items():
        if run.exists():
            shutil.rmtree(run)
        shutil.copytree(origin, run, ignore=functools.partial(_not_extended, origin))
        dumps = sorted(p.name for p in run.glob("replay_buffer-*"))
        kept = (
            f"with its replay buffer dump {dumps[-1]}"
            if dumps
            else "without a replay buffer dump: it refills its buffer"
        )
        print(f"{run}: starts from {origin} ({kept})")


def command(study: Study, train_py: Path) -> list[str]:
    """The Hydra multirun of ``recipes/train.py`` that runs the study's jobs, ``lanes`` at a time."""
    words = [
        sys.executable,
        str(train_py),
        "-m",
        f"recipe={study.recipe}",
        f"seed={','.join(map(str, study.seeds))}",
        f"output_dir={study.folder}/${{model.name}}__${{seed}}",
        "resume=true",
        "progress=false",
        "hydra/launcher=joblib",
        f"hydra.launcher.n_jobs={study.lanes}",
        f"hydra.sweep.dir={study.folder}/multirun",
    ]
    if study.models:
        words.append(f"model={','.join(study.models)}")
    if not any(o.startswith("logger.backend=") for o in study.overrides):
        words.append("logger.backend=csv")  # many runs at once: plain CSV scalars unless the study asks for wandb
    return words + list(study.overrides)


def composed_recipe(recipe: str, overrides: Sequence[str], train_py: Path, *, resolve: bool = False) -> dict:
    """The job config ``recipes/train.py`` composes for ``recipe=<recipe>`` and ``overrides`` (its ``--cfg job``,
    interpolations resolved with ``resolve``), as plain data.

    Raises:
        ValueError: the recipe or an override does not compose (Hydra's message).
    """
    import yaml

    out = subprocess.run(
        [sys.executable, str(train_py), f"recipe={recipe}", *overrides, "--cfg", "job", *(["--resolve"] * resolve)],
        capture_output=True,
        text=True,
    )
    if out.returncode:
        skip = ("pybullet build time", "provider=", "HYDRA_FULL_ERROR", "Available options", "Config search path")
        lines = [line.strip() for line in out.stderr.splitlines() if line.strip() and not line.strip().startswith(skip)]
        raise ValueError(f"recipe={recipe} does not compose: {'; '.join(lines[:4])}")
    return yaml.safe_load(out.stdout)


def recipe_model(study: Study, train_py: Path) -> str:
    """The model the recipe (with the study's overrides) trains: its composed ``model.name``.

    Raises:
        ValueError: the recipe or an override does not compose (Hydra's message).
    """
    return composed_recipe(study.recipe, study.overrides, train_py)["model"]["name"]


def run_status(run: Path) -> str | None:
    """``None`` for a finished run whose test flights are all written; else what is missing."""
    if (run / ERROR_FILE).is_file():
        return (run / ERROR_FILE).read_text().strip() or "failed"
    if not (run / "result.json").is_file():
        return "not finished (no result.json)"
    import json

    from torchrl_vaenav.plan_config import expand_corridors

    config = json.loads((run / "config.json").read_text())
    plan, flights = config.get("plan") or {}, config.get("eval", {}).get("final_flights", 0)
    folder = run / ("eval_best" if plan.get("checkpoint") == "best" else "eval")
    stems = expand_corridors(plan.get("corridors", []))
    missing = [s for s in stems if flights and not (folder / f"{s}.records.json").is_file()]
    checks = expand_corridors(plan.get("check", []), name="plan.check")
    unchecked = [s for s in checks if flights and not (run / "check" / f"{s}.records.json").is_file()]
    if missing:
        return f"test flights missing: {', '.join(missing)}"
    return f"check flights missing: {len(unchecked)} of {len(checks)} corridors" if unchecked else None


def summary_lines(run: Path) -> list[str]:
    """Finish share, Eq. 2 and distance of a finished run's test flights: one line per test corridor outside the
    plan's named sets, then one per set (``plan.sets``), the mean over its corridors as the report pools it, then
    the check corridors' mean (``plan.check``, validation-side) where they are flown."""
    import json

    from torchrl_vaenav.evaluation.metrics import mean_over_corridors, summarise
    from torchrl_vaenav.evaluation.plan import CHECK_FOLDER, EVAL_FOLDERS
    from torchrl_vaenav.evaluation.records import records_from_json
    from torchrl_vaenav.plan_config import PlanConfig, check_corridors, expand_corridors, plan_sets

    plan = PlanConfig(**(json.loads((run / "config.json").read_text()).get("plan") or {}))
    summaries = {}
    for stem in expand_corridors(plan.corridors):
        path = run / EVAL_FOLDERS[plan.checkpoint] / f"{stem}.records.json"
        records = next(iter(records_from_json(path.read_text(), source=str(path)).values()))
        summaries[stem] = summarise(records, len(records[0].layout))
    sets = plan_sets(plan)
    in_sets = {stem for members in sets.values() for stem in members}
    rows = [(stem, s, "") for stem, s in summaries.items() if stem not in in_sets]
    for name, members in sets.items():
        rows.append((name, mean_over_corridors([summaries[m] for m in members]), f", {len(members)} corridors pooled"))
    checks = check_corridors(plan)
    if checks and all((run / CHECK_FOLDER / f"{stem}.records.json").is_file() for stem in checks):
        flown = []
        for stem in checks:
            path = run / CHECK_FOLDER / f"{stem}.records.json"
            records = next(iter(records_from_json(path.read_text(), source=str(path)).values()))
            flown.append(summarise(records, len(records[0].layout)))
        rows.append(("check", mean_over_corridors(flown), f", {len(checks)} corridors pooled, validation-side"))
    lines = [
        f"  {name:<12} finish {100 * s['success_rate']:5.1f}%  Eq. 2 {100 * s['average_avoidance_rate']:5.1f}%  "
        f"distance {s['average_distance_m']:4.1f} m  ({s['flights']} flights of {plan.checkpoint}.pt{pooled})"
        for name, s, pooled in rows
    ]
    return lines + validation_lines(run)


def validation_lines(run: Path) -> list[str]:
    """The periodic evaluation that chose a finished run's best.pt (``result.json``'s ``best_eval``), the figures
    a screen compares recipes on: ``[]`` for a run without one (no evaluation scored, no ``result.json``, or a run
    of an older version)."""
    import json

    result = json.loads((run / "result.json").read_text()) if (run / "result.json").is_file() else {}
    best, ev = result.get("best_eval"), json.loads((run / "config.json").read_text()).get("eval", {})
    if not best:
        return []
    where = ", ".join(ev.get("layouts") or []) or "the training layout"
    rule, frames = ev.get("select", "eq2"), best.get("frames", "?")
    return [
        f"  {'validation':<12} finish {100 * best['success_rate']:5.1f}%  Eq. 2 "
        f"{100 * best['average_avoidance_rate']:5.1f}%  distance {best['average_distance_m']:4.1f} m  "
        f"({best['flights']} flights on {where} at frame {frames}: best.pt, chosen by eval.select={rule})"
    ]


def run_study(study: Study, *, train_py: Path, progress: bool = True) -> int:
    """Run the study's multirun (the joblib lanes) while a progress bar counts finished runs; then one status per
    run. Returns 0 when every run finished with all its test flights, else 1."""
    runs = study.run_dirs(recipe_model(study, train_py))
    sources = extension_sources(study, runs)
    study.folder.mkdir(parents=True, exist_ok=True)
    start_extensions(sources)
    log = study.folder / "study.log"
    env = dict(os.environ)
    if study.lanes > 1:  # one torch thread per lane: two lanes keep two cores busy without oversubscribing them
        env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    words = command(study, train_py)
    print(f"study {study.recipe}: {len(runs)} run(s) in {study.folder}, {study.lanes} at a time; log: {log}")
    with open(log, "a") as out:
        out.write(f"\n$ {shlex.join(words)}\n")
        out.flush()
        job = subprocess.Popen(words, stdout=out, stderr=subprocess.STDOUT, env=env)
        with tqdm(total=len(runs), desc=f"study {study.recipe}", unit="run", disable=not progress) as bar:
            while job.poll() is None:
                time.sleep(POLL_S)
                bar.update(sum(run_status(r) is None for r in runs) - bar.n)
            bar.update(sum(run_status(r) is None for r in runs) - bar.n)
    failed = []
    for run in runs:
        status = run_status(run)
        print(f"{run}: {'finished' if status is None else status}")
        if status is None:
            print("\n".join(summary_lines(run)))
        else:
            failed.append(run)
    if failed:
        if job.returncode:
            print(f"the multirun exited with status {job.returncode}; the end of {log}:\n{_tail(log)}", file=sys.stderr)
        print(
            f"\n{len(failed)} of {len(runs)} run(s) failed or are incomplete: {', '.join(r.name for r in failed)}; "
            f"see {log}. The same command resumes them.",
            file=sys.stderr,
        )
        return 1
    if job.returncode:
        print(f"the multirun exited with status {job.returncode}; see {log}", file=sys.stderr)
        return 1
    return 0


def _tail(path: Path, lines: int = 15) -> str:
    return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])


def main(argv: list[str] | None = None) -> int:
    from torchrl_vaenav.__main__ import recipe_path

    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    try:
        study, dry = parse(argv)
    except ValueError as err:
        print(f"error: {err}\n\nsee: python -m torchrl_vaenav study --help", file=sys.stderr)
        return 2
    train_py = recipe_path("train")
    try:
        model = recipe_model(study, train_py)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    try:
        sources = extension_sources(study, study.run_dirs(model))
    except FileNotFoundError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if dry:
        print(shlex.join(command(study, train_py)))
        print("\n".join(f"{r}" + (f" (from {sources[r]})" if r in sources else "") for r in study.run_dirs(model)))
        return 0
    return run_study(study, train_py=train_py)


if __name__ == "__main__":
    raise SystemExit(main())
