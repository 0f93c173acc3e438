"""What a training run counts and keeps: its counters, the seconds per part of the loop, the typed history of its
flights and evaluations, and the result :func:`~torchrl_vaenav.training.td3.train` returns.

Each is a small dataclass; a checkpoint holds them as plain records (:meth:`Counters.record`,
:meth:`History.record`), and a resumed run loads them back into the same objects (:func:`load_fields`), so the
parts of the trainer that hold a reference to them (the update lanes) see the loaded values.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from torchrl_vaenav import hardware, keys
from torchrl_vaenav.checkpoint import write_json_atomic
from torchrl_vaenav.envs.factory import EPISODE_REWARD
from torchrl_vaenav.evaluation.figures import obstacle_counts, obstacle_progress
from torchrl_vaenav.run_logs import counters_record
from torchrl_vaenav.training import buffer as rb

__all__ = [
    "Clock",
    "Counters",
    "History",
    "Timing",
    "TrainResult",
    "count_flights",
    "load_fields",
    "log_batch",
    "log_eval",
    "log_flight_video",
    "progress_bar",
    "say_stopping",
    "show_progress",
    "write_summary",
]

RECENT = 20  # the training flights that the running means (train/average_*_20_flights, the progress bar) cover


@dataclass
class Counters:
    frames: int = 0
    td3_updates: int = 0
    vae_updates: int = 0
    flights: int = 0
    vae_warm: bool = False
    best_eval: float = -math.inf
    train_seconds: float = 0.0
    vae_skipped: int = 0  # VAE updates skipped because the loss or a gradient was not finite
    td3_skipped: int = 0  # TD3 updates skipped because a loss was not finite


@dataclass
class Timing:
    """Seconds spent in each part of the loop."""

    collect: float = 0.0
    td3: float = 0.0
    vae: float = 0.0
    refresh: float = 0.0
    eval: float = 0.0
    checkpoint: float = 0.0

    @contextlib.contextmanager
    def __call__(self, part: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            setattr(self, part, getattr(self, part) + time.perf_counter() - t0)


@dataclass
class History:
    """Per finished training flight its reward, distance (m) and obstacles passed; per periodic evaluation its
    summary (with ``frames``)."""

    flight_reward: list[float] = field(default_factory=list)
    flight_distance: list[float] = field(default_factory=list)
    flight_passed: list[int] = field(default_factory=list)
    eval: list[dict] = field(default_factory=list)

    def record(self) -> dict:
        """As a checkpoint holds it: the evaluations as JSON text (their values stay plain, whatever they hold)."""
        flights = {f.name: list(getattr(self, f.name)) for f in dataclasses.fields(self) if f.name != "eval"}
        return {**flights, "eval": [json.dumps(e) for e in self.eval]}

    @classmethod
    def from_record(cls, record: dict) -> History:
        flights = {f.name: list(record[f.name]) for f in dataclasses.fields(cls) if f.name != "eval"}
        return cls(**flights, eval=[json.loads(e) for e in record["eval"]])

    def recent(self, name: str) -> float:
        """The mean of the last :data:`RECENT` values of ``name`` (``flight_reward``, ``flight_distance``)."""
        return float(np.mean(getattr(self, name)[-RECENT:]))


def load_fields(target, source) -> None:
    """Give the dataclass ``target`` every field of ``source`` (one of its type), in place."""
    for f in dataclasses.fields(target):
        setattr(target, f.name, getattr(source, f.name))


def counters_from(record: dict) -> Counters:
    """The counters of a checkpoint's record (fields it does not know are left out, absent ones start at 0)."""
    known = set(Counters.__dataclass_fields__)
    return Counters(**{k: v for k, v in record.items() if k in known})


def timing_from(record: dict) -> Timing:
    parts = set(Timing.__dataclass_fields__)
    return Timing(**{k: float(v) for k, v in record.items() if k in parts})


class Clock:
    """The training time of this process (``counters.train_seconds``): it counts only while the loop runs."""

    def __init__(self, counters: Counters) -> None:
        self.counters = counters
        self.mark: float | None = None

    def start(self) -> float:
        self.mark = time.perf_counter()
        return self.mark

    def tick(self) -> None:
        """Add the loop's time since the last call (nothing outside the loop)."""
        if self.mark is not None:
            now = time.perf_counter()
            self.counters.train_seconds += now - self.mark
            self.mark = now

    def stop(self) -> None:
        self.tick()
        self.mark = None


def count_flights(data, counters: Counters, history: History, logger) -> None:
    """Each training flight that ends in the batch ``data``: its reward, where it ended and how many obstacles it
    passed, into ``history`` and the logs."""
    done = data["next", "done"].reshape(-1)
    for reward, distance, passed in zip(
        data["next", EPISODE_REWARD].reshape(-1)[done].tolist(),
        data["next", keys.DISTANCE].reshape(-1)[done].tolist(),
        data["next", keys.OBSTACLES_PASSED].reshape(-1)[done].tolist(),
        strict=True,
    ):
        counters.flights += 1
        history.flight_reward.append(reward)
        history.flight_distance.append(distance)
        history.flight_passed.append(int(passed))
        if counters.flights % RECENT == 0:
            logger.log("train/average_reward_of_20_flights", history.recent("flight_reward"), counters.frames)
        logger.log("train/average_distance_last_20_flights", history.recent("flight_distance"), counters.frames)
        logger.log("train/flight_distance", distance, counters.frames)
        logger.log("train/flight_obstacles_passed", int(passed), counters.frames)


def log_batch(logger, losses: dict, counters: Counters, timing: Timing, *, lr: float | None, vae: bool) -> None:
    """A batch's last losses (one host sync per batch, not per update), the flights so far, the actor's learning
    rate ``lr`` where it anneals (else ``None``) and the rates of frames and updates (of the VAE's, with ``vae``)."""
    frames = counters.frames
    for k, v in losses.items():
        logger.log(f"train/{k}", float(v), frames)
    logger.log("train/flights", counters.flights, frames)
    if lr is not None:
        logger.log("train/actor_lr", lr, frames)
    logger.log("perf/env_frames_per_s", frames / max(counters.train_seconds, 1e-9), frames)
    logger.log("perf/td3_updates_per_s", counters.td3_updates / max(timing.td3, 1e-9), frames)
    if vae:
        logger.log("perf/vae_updates_per_s", counters.vae_updates / max(timing.vae, 1e-9), frames)


def log_eval(logger, summary: dict, frames: int) -> None:
    """A periodic evaluation's figures, and with ``eval.layouts`` each corridor's."""
    for k in ("average_avoidance_rate", "average_distance_m", "success_rate", "side_collisions"):
        logger.log(f"eval/{k}", summary[k], frames)
        for name, part in summary.get("layouts", {}).items():
            logger.log(f"eval/{name}/{k}", part[k], frames)


def log_flight_video(cfg, logger, out: Path, frames: int) -> Path:
    """``eval.video``: fly the checkpoint the plan reads once from the first test seed, write
    ``<out>/eval/flight.gif`` and log it through the run's logger."""
    from torchrl_vaenav.agent_io import load_agent
    from torchrl_vaenav.config import corridor_of
    from torchrl_vaenav.evaluation.plan import CHECKPOINT_FILES
    from torchrl_vaenav.evaluation.video import record_flight

    agent = load_agent(out / CHECKPOINT_FILES[cfg.plan.checkpoint])
    layout, layout_seed = corridor_of(cfg.plan.corridors[0])
    flight = record_flight(
        agent, out / "eval" / "flight.gif", layout=layout, layout_seed=layout_seed, seed=cfg.plan.seed
    )
    return logger.log_video("eval/flight", flight["path"], frames)


def say_stopping(signal_name: str) -> None:
    """What the loop prints at a first Ctrl-C or SIGTERM."""
    print(
        f"\n{signal_name}: stopping at the next safe point to save a checkpoint (send it again to abort)",
        file=sys.stderr,
    )


def progress_bar(cfg, frames_done: int):
    """The loop's progress bar over ``collector.total_frames`` (hidden with ``progress=false``)."""
    return tqdm(
        total=cfg.collector.total_frames,
        initial=frames_done,
        desc=f"{cfg.model.name} TD3",
        unit="frame",
        disable=not cfg.progress,
        dynamic_ncols=True,
    )


def show_progress(bar, counters: Counters, history: History, last_eval: dict | None) -> None:
    bar.set_postfix(
        flights=counters.flights,
        dist20=f"{history.recent('flight_distance'):.1f}" if history.flight_distance else "-",
        rew20=f"{history.recent('flight_reward'):.1f}" if history.flight_reward else "-",
        eval_R=f"{last_eval['average_avoidance_rate']:.2f}" if last_eval else "-",
    )


def write_summary(
    out: Path, counters: Counters, timing: Timing, history: History, last_eval, interrupted: bool, *, slots: int
) -> None:
    """``<out>/summary.json`` at the run's end (and ``training_obstacles.png`` once a training flight ended)."""
    summary = {
        "counters": counters_record(counters),  # best_eval: null while no evaluation scored
        "timing": vars(timing),
        # training flights per obstacle slot (1..9): how many got to it, how many passed it
        "training_flights_by_obstacle": obstacle_counts(history.flight_passed, slots=slots),
        "last_eval": last_eval,
        "interrupted": interrupted,
        "hardware": hardware.describe(),
    }
    write_json_atomic(out / "summary.json", summary, default=str)
    if history.flight_passed:
        obstacle_progress(history.flight_passed, out / "training_obstacles.png", slots=slots)


@dataclass
class TrainResult:
    output_dir: Path
    counters: Counters
    timing: Timing
    last_eval: dict | None
    best_eval: dict | None
    history: History = field(default_factory=History)
    interrupted: bool = False
    test: dict[str, dict] | None = None  # the test flights' summaries per corridor (train() fills it)
    # the replay buffer dump left beside latest.pt (None: none kept), and the run folder's largest size (bytes,
    # measured at each checkpoint of this process while two dumps exist; None: no checkpoint was written)
    buffer_dump: Path | None = None
    peak_disk_bytes: int | None = None

    def disk_line(self) -> str:
        """The run's disk use for its end lines: at the peak, now, and the buffer dump kept (where, how large)."""
        now = rb.dump_bytes(self.output_dir)
        peak = "" if self.peak_disk_bytes is None else f"{_size(max(self.peak_disk_bytes, now))} at the peak, "
        if self.buffer_dump is None:
            kept = "no replay buffer dump kept (replay_buffer.keep_last_dump=true keeps one to extend the run)"
        else:
            why = "to resume" if self.interrupted else "to extend the run"
            kept = f"replay buffer dump kept {why}: {self.buffer_dump} ({_size(rb.dump_bytes(self.buffer_dump))})"
        return f"disk: {peak}{_size(now)} left in the run directory; {kept}"


def _size(n: int) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e9 else f"{n / 1e6:.0f} MB"
