"""Kill -9 trials: a training run is killed again and again, some kills landing inside a checkpoint write,
and resumed each time; then every invariant that protects a researcher's hours is checked.

    python -m torchrl_vaenav.reliability kill --trials 20 --out runs/reliability/kill

After every kill: ``latest.pt`` (when one was written) loads (``weights_only``) and is not corrupt; no
temporary file is mistaken for a checkpoint. Kills that wait for a write land, in turn, inside a replay
buffer dump and inside a ``latest.pt`` write. At the end (one last uninterrupted resume to the frame budget):
the frame counter reaches the budget, the CSV curves hold every batch exactly once (no gap, no duplicate),
and the first kill's checkpoint is compared with an uninterrupted run of the same seed stopped at the same
frame count. With ``compare_after_resumes``, the killed-and-resumed run's TD3 and VAE update counts and
replay buffer size must lie within one collector batch of those of an uninterrupted run to the full budget
(a resume that refilled its buffer would lose ``init_random_frames`` of updates), and its TD3 loss curve must
have a point at every batch where the uninterrupted run's has one.
"""

from __future__ import annotations

import csv
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from torchrl_vaenav.agent_io import CHECKPOINT_KIND
from torchrl_vaenav.checkpoint import CheckpointError, load_checkpoint
from torchrl_vaenav.config import TrainConfig
from torchrl_vaenav.training.buffer import DUMP_PREFIX

ROOT = Path(__file__).resolve().parents[2]
FRAMES_PER_BATCH = 100
# the smoke preset's update rates (recipes/config/preset/smoke.yaml leaves them at TrainConfig's defaults):
# one collector batch earns this many updates, the bar for a resumed run's update counts
TD3_PER_BATCH = math.ceil(FRAMES_PER_BATCH * TrainConfig().optim.utd_ratio)
VAE_PER_BATCH = math.ceil(FRAMES_PER_BATCH / TrainConfig().vae.update_every)
REFILL_WARNING = "refills its replay buffer"  # what a resume without a usable buffer dump warns


@dataclass
class KillReport:
    trials: int = 0
    kills_during_write: int = 0
    kills_during_buffer_dump: int = 0  # of kills_during_write
    kills_during_best_write: int = 0  # of kills_during_write (full: best.pt, written after an evaluation improves)
    best_writes_missed: int = 0  # full: kills that waited for a best.pt write that did not come (killed then)
    kills_before_first_checkpoint: int = 0
    corrupt_checkpoints: int = 0
    resumed_from: list[int] = field(default_factory=list)
    final_frames: int = 0
    csv_rows: int = 0
    csv_gaps: int = 0
    csv_duplicates: int = 0
    compared_at_frames: int | None = None
    max_weight_difference: float | None = None  # a checkpoint written before any resume vs uninterrupted
    max_weight_difference_after_resumes: float | None = None  # the final checkpoint vs uninterrupted
    buffer_refills: int = 0  # resumes that found no usable buffer dump (and refilled the buffer)
    # the killed-and-resumed run at the budget, and an uninterrupted run of the same seed (compare_after_resumes)
    td3_updates: int | None = None
    vae_updates: int | None = None
    buffer_size: int | None = None
    reference_td3_updates: int | None = None
    reference_vae_updates: int | None = None
    reference_buffer_size: int | None = None
    loss_curve_points_missing: int | None = None  # batches with a TD3 loss in the reference but not here
    seconds: float = 0.0
    problems: list[str] = field(default_factory=list)

    @property
    def data_lost(self) -> bool:
        return bool(self.corrupt_checkpoints or self.csv_gaps or self.csv_duplicates or self.problems)


# --full: TrainConfig's defaults (no smoke preset) with the default logger (wandb, offline) and the periodic
# evaluation on, so kills also land inside best.pt writes; no final evaluation (eval.final_flights=0), which would
# add 100 flights to the last resume and to each reference run
FULL_EVAL_EVERY = 1000
FULL_CHECKPOINT_EVERY = 500
FULL_OVERRIDES = (
    "logger.backend=wandb",
    "logger.mode=offline",
    f"eval.every_frames={FULL_EVAL_EVERY}",
    "eval.flights=3",
    "eval.final_flights=0",
    f"checkpoint_every={FULL_CHECKPOINT_EVERY}",
    "progress=false",
)


def _command(
    out: Path, total_frames: int, *, resume: bool, seed: int, model: str, overrides=(), full: bool = False
) -> list[str]:
    size = (
        list(FULL_OVERRIDES)
        if full
        else ["preset=smoke", f"checkpoint_every={FRAMES_PER_BATCH}", "eval.every_frames=100000"]
    )
    return [
        sys.executable,
        str(ROOT / "recipes" / "train.py"),
        *size,
        f"model={model}",
        f"seed={seed}",
        f"output_dir={out}",
        f"resume={'true' if resume else 'false'}",
        f"collector.total_frames={total_frames}",
        f"collector.frames_per_batch={FRAMES_PER_BATCH}",
        "hydra.run.dir=" + str(out / "hydra"),
        *overrides,
    ]


def _launch(cmd: list[str], log: Path) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    with open(log, "ab") as f:
        return subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT, env=env)


def _checkpoint_frames(path: Path) -> int | None:
    """Frames of a loadable checkpoint, ``None`` when there is none; raises CheckpointError if corrupt."""
    if not path.is_file():
        return None
    return int(load_checkpoint(path, kind=CHECKPOINT_KIND)["counters"]["frames"])


# what a kill that waits for a write waits for: the temporary file or folder's pattern, and its name
WRITES = {
    "dump": (f".{DUMP_PREFIX}*.tmp", "during a buffer dump"),
    "latest": (".latest.pt.*.tmp", "during a latest.pt write"),
    "best": (".best.pt.*.tmp", "during a best.pt write"),
}


def _write_target(n: int, overrides=(), full: bool = False) -> str:
    """What the ``n``-th kill that waits for a write waits for, in turn: a buffer dump (unless
    ``replay_buffer.checkpoint=false``), a ``latest.pt`` write, and with ``full`` a ``best.pt`` write."""
    targets = (["dump"] if "replay_buffer.checkpoint=false" not in overrides else []) + ["latest"]
    targets += ["best"] if full else []
    return targets[n % len(targets)]


def _kill_during_write(proc: subprocess.Popen, out: Path, timeout: float, pattern: str = ".latest.pt.*.tmp") -> bool:
    """Poll for a temporary file or folder matching ``pattern`` (a checkpoint's, a buffer dump's) and kill the
    moment one appears (True if it did)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if any(out.glob(pattern)):
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            return True
        time.sleep(0.0005)
    if proc.poll() is None:  # no write seen in time: never leave the run going beside the next one
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        raise TimeoutError(f"no {pattern} appeared in {timeout:.0f} s")
    return False


def _csv_check(out: Path, report: KillReport) -> None:
    path = out / "csv" / "scalars" / "train" / "flights.csv"
    with open(path, newline="") as f:
        steps = [int(float(row[0])) for row in csv.reader(f) if row]
    report.csv_rows = len(steps)
    report.csv_duplicates = len(steps) - len(set(steps))
    expected = list(range(FRAMES_PER_BATCH, report.final_frames + 1, FRAMES_PER_BATCH))
    report.csv_gaps = len(set(expected) - set(steps))
    if sorted(steps) != steps:
        report.problems.append("CSV steps are not in increasing order")


def _steps(out: Path, name: str) -> set[int]:
    path = out / "csv" / "scalars" / f"{name}.csv"
    if not path.is_file():
        return set()
    with open(path, newline="") as f:
        return {int(float(row[0])) for row in csv.reader(f) if row}


def _compare_updates(run: dict, reference: dict, run_dir: Path, reference_dir: Path, report: KillReport) -> None:
    """Update counts, buffer size and TD3 loss curve of the resumed run against the uninterrupted one."""

    def size(ckpt: dict) -> int | None:
        record = ckpt.get("replay_buffer")
        return None if record is None else int(record["length"])

    report.td3_updates, report.vae_updates = run["counters"]["td3_updates"], run["counters"]["vae_updates"]
    report.reference_td3_updates = reference["counters"]["td3_updates"]
    report.reference_vae_updates = reference["counters"]["vae_updates"]
    report.buffer_size, report.reference_buffer_size = size(run), size(reference)
    bars = [
        ("TD3 updates", report.td3_updates, report.reference_td3_updates, TD3_PER_BATCH),
        ("VAE updates", report.vae_updates, report.reference_vae_updates, VAE_PER_BATCH),
        ("replay buffer size", report.buffer_size, report.reference_buffer_size, FRAMES_PER_BATCH),
    ]
    for what, got, expected, bar in bars:
        if got is None or expected is None or abs(got - expected) > bar:
            report.problems.append(
                f"{what}: {got} after the kills and resumes, {expected} uninterrupted (bar: within one batch, {bar})"
            )
    curve = "train/loss_qvalue"
    report.loss_curve_points_missing = len(_steps(reference_dir, curve) - _steps(run_dir, curve))
    if report.loss_curve_points_missing:
        report.problems.append(
            f"the TD3 loss curve lacks {report.loss_curve_points_missing} points the uninterrupted run has"
        )


def _max_difference(a: dict, b: dict) -> float:
    worst = 0.0
    for part in ("actor", "loss", "vae"):
        if part not in a:
            continue
        for key, tensor in a[part].items():
            other = b[part][key]
            if torch.is_floating_point(tensor):
                worst = max(worst, float((tensor - other).abs().max()) if tensor.numel() else 0.0)
    return worst


def _reference(
    out: Path, frames: int, seed: int, model: str, log: Path, report: KillReport, overrides=(), full: bool = False
) -> dict | None:
    """An uninterrupted run of the same seed to ``frames``: its final checkpoint."""
    cmd = _command(out, frames, resume=False, seed=seed, model=model, overrides=overrides, full=full)
    if _launch(cmd, log).wait() != 0:
        report.problems.append(f"the uninterrupted reference run to {frames} frames failed (see {log})")
        return None
    return load_checkpoint(out / "latest.pt", kind=CHECKPOINT_KIND)


def run(
    out: str | Path,
    *,
    trials: int = 20,
    total_frames: int = 8000,
    model: str = "stm",
    seed: int = 0,
    write_every: int = 3,
    kill_window: tuple[float, float] = (5.0, 15.0),
    rng_seed: int = 0,
    compare: bool = True,
    compare_after_resumes: bool = True,
    overrides: tuple[str, ...] = (),
    full: bool = False,
    write_timeout: float = 600.0,
    progress=print,
) -> KillReport:
    """Run the trials (see the module docstring). ``write_every``: every n-th kill waits for a checkpoint
    write; the others land at a uniformly random time in ``kill_window`` seconds after launch.
    ``compare_after_resumes``: also train an uninterrupted run to the full budget and compare.
    ``overrides``: more ``recipes/train.py`` overrides for every run (e.g. ``replay_buffer.checkpoint=false``).
    ``full``: the run at TrainConfig's defaults instead of the smoke preset, with the wandb logger (offline) and
    the periodic evaluation on (:data:`FULL_OVERRIDES`); kills that wait for a write then land, in turn, inside
    a buffer dump, a ``latest.pt`` write and a ``best.pt`` write. ``write_timeout``: how long a kill waits for
    its write (s) before it is recorded as a problem (a buffer dump, ``latest.pt``) or as missed (``best.pt``,
    written only when an evaluation improves), and the run is killed anyway."""
    if trials < 1 or total_frames < 2 * FRAMES_PER_BATCH:
        raise ValueError(f"need trials >= 1 and total_frames >= {2 * FRAMES_PER_BATCH}, got {trials}, {total_frames}")
    out = Path(out)
    if out.exists():
        shutil.rmtree(out)
    run_dir, log = out / "run", out / "log.txt"
    out.mkdir(parents=True)
    rng = random.Random(rng_seed)
    report, start = KillReport(), time.monotonic()
    first_copy = None
    for trial in range(trials):
        before = _checkpoint_frames(run_dir / "latest.pt")
        cmd = _command(run_dir, total_frames, resume=True, seed=seed, model=model, overrides=overrides, full=full)
        proc = _launch(cmd, log)
        during = write_every > 0 and trial % write_every == write_every - 1
        target = _write_target(trial // max(write_every, 1), overrides, full) if during else None
        if target:
            pattern = WRITES[target][0]
            try:
                killed = _kill_during_write(proc, run_dir, timeout=write_timeout, pattern=pattern)
            except TimeoutError as err:
                if target != "best":
                    report.problems.append(f"trial {trial}: {err}; killed it (see {log})")
                    break
                # best.pt is written only when an evaluation improves on the best one: none may come in time
                report.best_writes_missed += 1
                target, killed = None, True
        else:
            try:
                proc.wait(timeout=rng.uniform(*kill_window))
                killed = False
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGKILL)
                proc.wait()
                killed = True
        if not killed:
            if proc.returncode != 0:
                report.problems.append(f"trial {trial}: the run exited with {proc.returncode} (see {log})")
            progress(f"trial {trial}: the run finished before the kill")
            break
        report.trials += 1
        report.kills_during_write += target is not None
        report.kills_during_buffer_dump += target == "dump"
        report.kills_during_best_write += target == "best"
        try:
            frames = _checkpoint_frames(run_dir / "latest.pt")
        except CheckpointError as err:
            report.corrupt_checkpoints += 1
            report.problems.append(f"trial {trial}: {err}")
            break
        if frames is None:
            report.kills_before_first_checkpoint += 1
        else:
            report.resumed_from.append(frames)
            if before is not None and frames < before:
                report.problems.append(f"trial {trial}: the checkpoint went back from {before} to {frames} frames")
            if first_copy is None and frames > 0:
                first_copy = out / f"first_kill_{frames}.pt"
                shutil.copy2(run_dir / "latest.pt", first_copy)
        when = WRITES[target][1] if target else "at a random time"
        progress(f"trial {trial}: killed {when}; latest.pt at {frames} frames")
    final = _launch(
        _command(run_dir, total_frames, resume=True, seed=seed, model=model, overrides=overrides, full=full), log
    )
    if final.wait() != 0:
        report.problems.append(f"the final resume exited with {final.returncode} (see {log})")
    report.final_frames = _checkpoint_frames(run_dir / "latest.pt") or 0
    if report.final_frames != total_frames:
        report.problems.append(f"the run ended at {report.final_frames} frames, not {total_frames}")
    _csv_check(run_dir, report)
    report.buffer_refills = log.read_text(errors="replace").count(REFILL_WARNING)
    if compare:
        final = load_checkpoint(run_dir / "latest.pt", kind=CHECKPOINT_KIND)
        if compare_after_resumes:
            reference = _reference(out / "uninterrupted_full", total_frames, seed, model, log, report, overrides, full)
            if reference is not None:
                report.max_weight_difference_after_resumes = _max_difference(final, reference)
                _compare_updates(final, reference, run_dir, out / "uninterrupted_full", report)
        if first_copy is not None:
            frames = int(first_copy.stem.rsplit("_", 1)[1])
            reference = _reference(out / "uninterrupted_first", frames, seed, model, log, report, overrides, full)
            if reference is not None:
                report.compared_at_frames = frames
                report.max_weight_difference = _max_difference(
                    load_checkpoint(first_copy, kind=CHECKPOINT_KIND), reference
                )
    report.seconds = time.monotonic() - start
    return report
