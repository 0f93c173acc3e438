"""The reproduction study's report: small artifacts of every run under ``results/``, and the tables and
figures of ``docs/results.md`` regenerated from them alone.

A study directory holds one folder per run, ``<group>__<seed>`` (``stm__0``, ``stm_ou__0``, ...), and a
``reference`` folder for the scripted policy. :func:`collect_run` copies what the report needs from a
run directory (configuration, summary, logged scalars, evaluation records, the VAE's depth error per
obstacle); :func:`write_report` reads only those copies.
"""

from __future__ import annotations

import json
import math
import shutil
import warnings
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from torchrl_vaenav import hardware
from torchrl_vaenav.checkpoint import atomic_write, write_json_atomic
from torchrl_vaenav.evaluation.figures import depth_avoidance_figure
from torchrl_vaenav.evaluation.metrics import mean_over_corridors, success_rate, summarise
from torchrl_vaenav.evaluation.records import FlightRecord, records_from_json
from torchrl_vaenav.evaluation.stats import flight_intervals, seed_aggregate
from torchrl_vaenav.plan_config import expand_corridors

N_OBSTACLES = 9
REFERENCE = "reference"
# The paper's Table 5-8 figures on its training corridor (average flight distance m, Equation 2).
PAPER_TRAIN = {
    "stm": (22.6, 0.864),
    "continuous": (19.8, 0.816),
    "single": (14.7, 0.738),
    "mobilenet": (8.4, 0.538),
}
PAPER_REARRANGED_STM_RATE = 0.70  # section 4.6: "only the short-term memory model still has a 70% rate"
PAPER_REARRANGED = {"stm": f"about {100 * PAPER_REARRANGED_STM_RATE:.0f}%"}  # the paper's rearranged figures
# evaluations of a run's best.pt (chosen on the periodic evaluation, seeds 10000+) live in eval_best/; their
# layout stems carry this prefix ("best-train"), those of latest.pt (eval/) none
BEST = "best-"
EVAL_FOLDERS = {"eval": "", "eval_best": BEST}
CHECK = "check"  # the check corridors' flights (plan.check), kept apart from the test flights: StudyRun.checks


@dataclass
class StudyRun:
    """One trained run (or the reference policy) as the report sees it."""

    name: str
    group: str
    seed: int | None
    config: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)
    evals: dict[str, list[FlightRecord]] = field(default_factory=dict)  # layout stem -> records
    # the check corridors' flights (check/, plan.check: validation-side, never a test figure): stem -> records
    checks: dict[str, list[FlightRecord]] = field(default_factory=dict)
    depth: dict[int, float] = field(default_factory=dict)  # obstacle id -> depth error (m)
    path: Path | None = None

    @property
    def model(self) -> str:
        return self.config.get("model", {}).get("name", self.group)

    @property
    def hardware(self) -> str:
        return hardware.label(self.summary.get("hardware"))


def split_name(name: str) -> tuple[str, int | None]:
    """``stm_ou__2`` -> ``("stm_ou", 2)``; ``reference`` -> ``("reference", None)``."""
    group, sep, seed = name.rpartition("__")
    if not sep:
        return name, None
    if not seed.isdigit():
        raise ValueError(f"run folder {name!r} should be named <group>__<seed>, like stm__0")
    return group, int(seed)


def _copy(src: Path, dst: Path) -> None:
    """``shutil.copy2`` through a temporary file: an interrupted collection leaves no half-copied file."""
    atomic_write(dst, lambda tmp: shutil.copy2(src, tmp))


def collect_run(run: str | Path, dest: str | Path, *, depth_frames=None) -> Path:
    """Copy a run's small artifacts to ``dest``: config, summary, result, scalars, evaluations, and the
    depth error per obstacle of its VAE on ``depth_frames`` (a TensorDict from
    :func:`~torchrl_vaenav.training.vae_pretrain.collect_frames`), when given and the model has a VAE.

    Raises:
        ValueError: the run's ``config.json`` or ``summary.json`` is truncated or not a JSON object
            (nothing is copied then).
    """
    run, dest = Path(run), Path(dest)
    if not run.is_dir():
        raise FileNotFoundError(f"{run} is not a run directory")
    for name in ("config.json", "summary.json"):  # refuse a half-written run before copying any of it
        if (run / name).is_file():
            _read_json(run, name)
    dest.mkdir(parents=True, exist_ok=True)
    for name in ("config.json", "summary.json", "result.json"):
        if (run / name).is_file():
            _copy(run / name, dest / name)
    summary = dest / "summary.json"
    if summary.is_file():
        data = _read_json(dest, "summary.json")
        stale = "hardware" not in data  # runs made before summaries named their machine
        if stale:
            data["hardware"] = {**hardware.describe(), "note": "recorded when the run was collected"}
        counters = data.get("counters")
        best = counters.get("best_eval") if isinstance(counters, dict) else None
        if isinstance(best, float) and not math.isfinite(best):  # -Infinity, as runs wrote it before it was null
            counters["best_eval"], stale = None, True
        if stale:
            write_json_atomic(summary, data)
    if (run / "csv" / "scalars").is_dir():
        shutil.copytree(run / "csv" / "scalars", dest / "scalars", dirs_exist_ok=True)
    for folder in (*EVAL_FOLDERS, CHECK):
        if (run / folder).is_dir():
            (dest / folder).mkdir(exist_ok=True)
            for path in (run / folder).glob("*"):
                if path.suffix in (".csv", ".md", ".json", ".png"):  # .png: the flight-end figures
                    _copy(path, dest / folder / path.name)
    checkpoint = run / "latest.pt"
    if depth_frames is not None and checkpoint.is_file():
        from torchrl_vaenav.agent_io import load_agent
        from torchrl_vaenav.evaluation.depth import depth_error_by_obstacle

        agent = load_agent(checkpoint)
        if agent.vae is not None:
            errors = depth_error_by_obstacle(agent.vae.eval(), depth_frames)
            write_json_atomic(dest / "depth_by_obstacle.json", errors)
    return dest


class StudyWarning(UserWarning):
    """A run folder the report skipped: a file it needs is missing, truncated or damaged."""


def _read_json(folder: Path, name: str) -> dict:
    """``folder/name`` as a JSON object; ``ValueError`` naming the file when it is unreadable or truncated."""
    try:
        data = json.loads((folder / name).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{name} is unreadable or not valid JSON ({err}): it is truncated or damaged") from None
    if not isinstance(data, dict):
        raise ValueError(f"{name} holds a JSON {type(data).__name__}, expected an object")
    return data


def _records(folder: Path, path: Path) -> list[FlightRecord]:
    name = str(path.relative_to(folder))
    try:
        results = records_from_json(path.read_text(), source=name)
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{name} is unreadable ({err})") from None
    if len(results) != 1:
        raise ValueError(f"{name}: expected the records of one policy, found {list(results)}")
    (records,) = results.values()
    if not records:
        raise ValueError(f"{name} holds no flights")
    return records


def _check_scalars(folder: Path) -> None:
    """The training curves' scalars must be there and parse (a half-written CSV row is refused)."""
    from torchrl_vaenav.evaluation.figures import DISTANCE, REWARD
    from torchrl_vaenav.run_logs import read_scalars

    try:
        scalars = read_scalars(folder)
    except FileNotFoundError:
        raise ValueError("scalars/ is missing: the run's logged scalars were not collected") from None
    except (OSError, ValueError, UnicodeDecodeError) as err:
        raise ValueError(f"a file under scalars/ is truncated or damaged ({err})") from None
    for name in (REWARD, DISTANCE):
        if not scalars.get(name):
            raise ValueError(f"scalars/{name}.csv is missing or empty")


def load_run(folder: str | Path) -> StudyRun:
    """One run folder of a study. A trained run needs ``config.json``, ``summary.json`` and the training
    curves' ``scalars/``; the ``reference`` folder only its evaluations. Every file present must parse; the test
    flights (``eval/``, ``eval_best/``) become ``evals``, the check corridors' (``check/``) ``checks``.

    Raises:
        ValueError: naming the file that is missing, truncated or damaged.
    """
    folder = Path(folder)
    group, seed = split_name(folder.name)
    run = StudyRun(folder.name, group, seed, path=folder)
    for attr, name in (("config", "config.json"), ("summary", "summary.json")):
        if (folder / name).is_file():
            setattr(run, attr, _read_json(folder, name))
        elif group != REFERENCE:
            raise ValueError(f"{name} is missing: the run's training has not finished or it was not collected")
    if not isinstance(run.config.get("model", {}), dict) or not isinstance(run.summary.get("counters", {}), dict):
        raise ValueError("config.json or summary.json does not have the layout recipes/train.py writes")
    if group != REFERENCE:
        _check_scalars(folder)
    for sub, prefix in EVAL_FOLDERS.items():
        for path in sorted((folder / sub).glob("*.records.json")):
            run.evals[prefix + path.name.removesuffix(".records.json")] = _records(folder, path)
    for path in sorted((folder / CHECK).glob("*.records.json")):
        run.checks[path.name.removesuffix(".records.json")] = _records(folder, path)
    if (folder / "depth_by_obstacle.json").is_file():
        depth = _read_json(folder, "depth_by_obstacle.json")
        try:
            run.depth = {int(k): float(v["depth_error_m"]) for k, v in depth.items()}
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"depth_by_obstacle.json: expected {{obstacle id: {{depth_error_m}}}} ({err!r})") from None
    return run


def load_study(root: str | Path, *, on_skip: Callable[[str], None] | None = None) -> list[StudyRun]:
    """Every run folder under ``root`` with its evaluations (``eval/<layout>.records.json``).

    A folder that :func:`load_run` refuses (a file missing, truncated or damaged, or a name that is not
    ``<group>__<seed>``) is skipped: ``on_skip`` gets one line naming the run and the file (by default a
    :class:`StudyWarning`).
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no study directory")
    runs = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        try:
            runs.append(load_run(folder))
        except ValueError as err:
            line = f"skipped run {folder.name}: {err}"
            if on_skip is None:
                warnings.warn(line, StudyWarning, stacklevel=2)
            else:
                on_skip(line)
    return runs


def groups_of(runs: Sequence[StudyRun]) -> dict[str, list[StudyRun]]:
    out = defaultdict(list)
    for run in runs:
        out[run.group].append(run)
    return dict(out)


def layout_family(stem: str) -> str:
    """``random-1001`` -> ``random``: held-out random corridors (one fixed corridor each) are pooled per run.
    ``random`` alone (a training run's final evaluation, a new corridor every flight) is kept apart. A best.pt
    evaluation keeps its prefix: ``best-random-1001`` -> ``best-random``."""
    prefix = BEST if stem.startswith(BEST) else ""
    stem = stem.removeprefix(prefix)
    if stem.startswith("random-"):
        return prefix + "random"
    return prefix + ("random-every-flight" if stem == "random" else stem)


def set_stems(run: StudyRun, family: str, sets: Mapping[str, Sequence[str]] | None = None) -> list[str] | None:
    """The evaluated stems of ``family`` when it names a set (``fresh``, or ``best-fresh`` for best.pt's flights) of
    ``sets`` (``plan.sets``; by default the run's recorded plan's), else ``None``."""
    prefix = BEST if family.startswith(BEST) else ""
    if sets is None:
        plan = run.config.get("plan")
        sets = (plan.get("sets") or {}) if isinstance(plan, dict) else {}
    members = sets.get(family.removeprefix(prefix))
    if not members:
        return None
    return [prefix + s for s in expand_corridors(list(members)) if prefix + s in run.evals]


def run_summary(run: StudyRun, family: str, sets: Mapping[str, Sequence[str]] | None = None) -> dict | None:
    """A run's metrics on a layout family (or a set, :func:`set_stems`), or ``None``: over the corridors of
    ``random`` or of a set, their :func:`~torchrl_vaenav.evaluation.metrics.mean_over_corridors` (shares and
    distance averaged, flights and side collisions summed)."""
    stems = set_stems(run, family, sets)
    if stems is None:
        stems = [s for s in run.evals if layout_family(s) == family]
    if not stems:
        return None
    parts = [summarise(run.evals[s], N_OBSTACLES) for s in stems]
    out = mean_over_corridors(parts)
    out["corridors"] = len(stems)
    if len(stems) == 1:
        out["times_avoided"] = parts[0]["times_avoided"]
        out["avoidance_rates"] = parts[0]["avoidance_rates"]
        out["order"] = run.evals[stems[0]][0].layout
    return out


def check_summary(run: StudyRun, stems: Sequence[str]) -> dict | None:
    """A run's metrics over the check corridors ``stems`` (``plan.check``'s, flown into ``check/``), each corridor
    counting once (:func:`~torchrl_vaenav.evaluation.metrics.mean_over_corridors`); ``None`` unless all are flown."""
    if not stems or any(s not in run.checks for s in stems):
        return None
    out = mean_over_corridors([summarise(run.checks[s], N_OBSTACLES) for s in stems])
    out["corridors"] = len(stems)
    return out


def _fmt_interval(agg, scale=1.0, digits=1, unit="", flights=None):
    """IQM [95% CI over seeds]; with one seed, the point and (when given) its interval over flights."""
    if agg.seeds < 2:
        if flights is not None:
            return f"{flights.format(scale, digits, unit)} (1 seed; CI over flights)"
        return f"{scale * agg.iqm.point:.{digits}f}{unit} (1 seed)"
    return agg.iqm.format(scale, digits, unit)


def _flight_ci(run: StudyRun, family: str) -> dict | None:
    """Intervals over the flights of a run's one corridor of ``family`` (None for pooled corridors)."""
    stems = set_stems(run, family)
    if stems is None:
        stems = [s for s in run.evals if layout_family(s) == family]
    return flight_intervals(run.evals[stems[0]], N_OBSTACLES) if len(stems) == 1 else None


def summary_table(groups: dict[str, list[StudyRun]], family: str) -> list[str]:
    """Average distance, Equation 2 and the finish share (flights that pass every obstacle) per group: each seed,
    IQM (and for distance and Eq. 2 the mean) with 95% intervals over seeds."""
    lines = [
        "| model | seeds | distance per seed (m) | distance IQM [95% CI] | distance mean [95% CI] "
        "| Eq. 2 per seed | Eq. 2 IQM [95% CI] | Eq. 2 mean [95% CI] | finish per seed | finish IQM [95% CI] "
        "| side collisions / 100 flights | paper |",
        "|---" * 12 + "|",
    ]
    for group, runs in groups.items():
        rows = [(r, s) for r in runs if (s := run_summary(r, family)) is not None]
        if not rows:
            continue
        dist = seed_aggregate([s["average_distance_m"] for _, s in rows])
        rate = seed_aggregate([s["average_avoidance_rate"] for _, s in rows])
        finish = seed_aggregate([s["success_rate"] for _, s in rows])
        ci = _flight_ci(rows[0][0], family) if len(rows) == 1 else None
        side = np.mean([100 * s["side_collisions"] / s["flights"] for _, s in rows])
        paper = "-"
        if family == "train" and group in PAPER_TRAIN:
            paper = f"{PAPER_TRAIN[group][0]} m / {100 * PAPER_TRAIN[group][1]:.1f}%"
        if family == "rearranged" and group in PAPER_REARRANGED:
            paper = PAPER_REARRANGED[group]
        seeds = "-" if group == REFERENCE else str(len(rows))
        dist_iqm = _fmt_interval(dist, flights=ci and ci["average_distance_m"])
        rate_iqm = _fmt_interval(rate, 100, unit="%", flights=ci and ci["average_avoidance_rate"])
        finish_iqm = _fmt_interval(finish, 100, unit="%", flights=ci and ci["success_rate"])
        lines.append(
            f"| {group} | {seeds} | {', '.join(f'{v:.1f}' for v in dist.values)} | {dist_iqm} "
            f"| {dist.mean.format() if dist.seeds > 1 else '-'} "
            f"| {', '.join(f'{100 * v:.1f}%' for v in rate.values)} | {rate_iqm} "
            f"| {rate.mean.format(100, unit='%') if rate.seeds > 1 else '-'} "
            f"| {', '.join(f'{100 * v:.1f}%' for v in finish.values)} | {finish_iqm} | {side:.0f} | {paper} |"
        )
    return lines


def budget(run: StudyRun) -> dict:
    """What a run was trained with: env frames, TD3 updates and their batch size, VAE updates, minutes (None where
    the run's record holds no training time: runs whose last process was killed before writing it)."""
    c = run.summary.get("counters", {})
    seconds = c.get("train_seconds")
    return {
        "frames": c.get("frames"),
        "td3_updates": c.get("td3_updates"),
        "batch_size": run.config.get("replay_buffer", {}).get("batch_size"),
        "vae_updates": c.get("vae_updates"),
        "minutes": seconds / 60 if seconds else None,
    }


def minutes_label(minutes: float | None) -> str:
    """``"24.6"``, or ``"not recorded"``."""
    return "not recorded" if minutes is None else f"{minutes:.1f}"


def _distinct(budgets: Sequence[dict], key: str) -> str:
    """The distinct values of ``key`` over runs, ``"37200"`` or ``"150, 300"`` (``?`` when none is recorded)."""
    return ", ".join(str(v) for v in sorted({b[key] for b in budgets if b[key] is not None})) or "?"


def budget_label(runs: Sequence[StudyRun]) -> str:
    """``"37200 TD3 updates at batch 128"`` over a group's runs, every distinct figure named (``"7084, 7200 TD3
    updates at batch 32"`` where a resumed run made fewer updates; ``?`` where no record has a figure)."""
    budgets = [budget(run) for run in runs]
    return f"{_distinct(budgets, 'td3_updates')} TD3 updates at batch {_distinct(budgets, 'batch_size')}"


def budget_table(groups: dict[str, list[StudyRun]], family: str = "train") -> list[str]:
    """Section 4.5's comparison: each group's training budget (frames, TD3 updates x batch, VAE updates,
    wall clock) beside what it reached on ``family``, so models are compared at equal updates or equal time."""
    lines = [
        "| model | seeds | env frames | TD3 updates x batch | VAE updates | training time per run (min, median) "
        "| hardware | distance IQM (m) | Eq. 2 IQM | finish IQM |",
        "|---" * 10 + "|",
    ]
    for group, runs in groups.items():
        rows = [(r, s) for r in runs if (s := run_summary(r, family)) is not None and r.group != REFERENCE]
        if not rows:
            continue
        budgets = [budget(r) for r, _ in rows]
        cell = {key: _distinct(budgets, key) for key in ("frames", "td3_updates", "batch_size", "vae_updates")}
        dist = seed_aggregate([s["average_distance_m"] for _, s in rows])
        rate = seed_aggregate([s["average_avoidance_rate"] for _, s in rows])
        finish = seed_aggregate([s["success_rate"] for _, s in rows])
        recorded = [b["minutes"] for b in budgets if b["minutes"] is not None]
        minutes = float(np.median(recorded)) if recorded else None
        machines = "; ".join(sorted({r.hardware for r, _ in rows}))
        lines.append(
            f"| {group} | {len(rows)} | {cell['frames']} | {cell['td3_updates']} x {cell['batch_size']} "
            f"| {cell['vae_updates']} "
            f"| {minutes_label(minutes)} | {machines} | {dist.iqm.point:.1f} | {100 * rate.iqm.point:.1f}% "
            f"| {100 * finish.iqm.point:.1f}% |"
        )
    return lines


def side_table(groups: dict[str, list[StudyRun]], families: Sequence[str]) -> list[str]:
    """Table 10: side collisions and all collisions per 100 flights, per model and layout family, beside the
    flights of 100 that finish (pass every obstacle), all means over seeds and corridors."""
    lines = ["| model | " + " | ".join(f"{f}: side / all collisions / finishes" for f in families) + " |"]
    lines.append("|---" * (len(families) + 1) + "|")
    for group, runs in groups.items():
        cells = []
        for family in families:
            side, hits, finish = [], [], []
            for run in runs:
                for stem, records in run.evals.items():
                    if layout_family(stem) == family:
                        side.append(100 * sum(r.side_collision for r in records) / len(records))
                        hits.append(100 * sum(r.collided_obstacle != -1 for r in records) / len(records))
                        finish.append(100 * success_rate(records))
            cells.append(f"{np.mean(side):.0f} / {np.mean(hits):.0f} / {np.mean(finish):.0f}" if side else "-")
        lines.append(f"| {group} | " + " | ".join(cells) + " |")
    return lines


def obstacle_table(groups: dict[str, list[StudyRun]], family: str) -> list[str]:
    """Tables 5-9: per obstacle in flight order, times avoided and avoidance rate, averaged over seeds; the last
    obstacle's times avoided are the flights that finish, shown once, beside Eq. 2 and the distance."""
    orders, cells = set(), {}
    for group, runs in groups.items():
        rows = [s for r in runs if (s := run_summary(r, family)) is not None and "order" in s]
        if rows:
            orders.update(s["order"] for s in rows)
            t = np.mean([s["times_avoided"] for s in rows], axis=0)
            means = [np.mean([s[k] for s in rows]) for k in ("average_avoidance_rate", "average_distance_m")]
            cells[group] = (t, np.mean([s["avoidance_rates"] for s in rows], axis=0), *means)
    if len(orders) != 1:
        return []
    order = orders.pop()
    heads = [*(f"O{i}" for i in order[:-1]), f"O{order[-1]}: finishes"]
    lines = ["| model | " + " | ".join(heads) + " | Eq. 2 | distance (m) |", "|---" * (len(order) + 3) + "|"]
    for group, (t, r, eq2, dist) in cells.items():
        cell = [f"{a:.0f} ({100 * b:.0f}%)" for a, b in zip(t, r, strict=True)]
        lines.append(f"| {group} | " + " | ".join(cell) + f" | {100 * eq2:.1f}% | {dist:.1f} |")
    return lines


def depth_vs_avoidance(groups: dict[str, list[StudyRun]], path: Path | None = None) -> tuple[list[str], float | None]:
    """Per obstacle of the train corridor: the VAE's depth error against the avoidance rate R_n of the same
    run; the lines of a table, and Spearman's rank correlation over every (run, obstacle) pair whose obstacle
    some test flight reached."""
    import scipy.stats

    pairs = []  # (group, obstacle, depth error, rate)
    for group, runs in groups.items():
        for run in runs:
            s = run_summary(run, "train")
            if not run.depth or s is None or "order" not in s:
                continue
            reached = [s["flights"], *s["times_avoided"][:-1]]
            for obstacle, rate, n in zip(s["order"], s["avoidance_rates"], reached, strict=True):
                # an obstacle no test flight reached has no avoidance rate to compare (R_n = 0 by convention)
                if obstacle in run.depth and n > 0:
                    pairs.append((group, obstacle, run.depth[obstacle], rate))
    if not pairs:
        return [], None
    rho = None
    if len(pairs) > 2:
        rho = float(scipy.stats.spearmanr([p[2] for p in pairs], [p[3] for p in pairs]).statistic)
    lines = ["| obstacle | depth error (m), mean over runs | R_n, mean over runs |", "|---|---|---|"]
    for obstacle in sorted({p[1] for p in pairs}):
        sel = [p for p in pairs if p[1] == obstacle]
        depth, rate = np.mean([p[2] for p in sel]), np.mean([p[3] for p in sel])
        lines.append(f"| O{obstacle} | {depth:.2f} | {100 * rate:.0f}% |")
    if path is not None:
        depth_avoidance_figure(pairs, path, rho=rho, order=list(groups))
    return lines, rho
