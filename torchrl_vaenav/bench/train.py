"""Where the training time goes, per model: a short real training run with the default settings.

Runs :class:`~torchrl_vaenav.training.Trainer` for ``frames`` env frames after ``init`` random frames
(no evaluation, CSV logging) and reports env frames/s, TD3 and VAE updates/s and the seconds spent
collecting (render + VAE encode + policy), in TD3 updates, in VAE updates. A separate loop over the same
env splits collection into its render and encode parts.

It also prints what bounds such a run on this machine's cores (:func:`core_bound`): the core-seconds its parts
took, the frames/s it would reach if that work kept every core busy all the time, and the share of that bound
the run reached (how well the loop overlaps its parts).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from torchrl_vaenav import keys
from torchrl_vaenav.bench.update import synthetic_batch
from torchrl_vaenav.config import TrainConfig
from torchrl_vaenav.envs.factory import make_env
from torchrl_vaenav.models import resolve_trunk
from torchrl_vaenav.training import Trainer
from torchrl_vaenav.training.lanes import LANE_THREADS


def _collection_split(cfg: TrainConfig, vae, steps: int = 200) -> dict:
    env = make_env(cfg, vae, seed=0)
    base = env.base_env
    td = env.reset()
    render = encode = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        base.sim._camera.render(base.sim.position)
        render += time.perf_counter() - t0
        if vae is not None:
            t0 = time.perf_counter()
            vae.encode(td[keys.PIXELS])
            encode += time.perf_counter() - t0
    env.close()
    return {
        "render_ms_per_frame": round(1e3 * render / steps, 2),
        "encode_ms_per_frame": round(1e3 * encode / steps, 2),
    }


def core_bound(*, frames: int, seconds: dict, workers: int, cores: int, one_thread_lanes: bool) -> dict:
    """The work of a run in core-seconds, and the frames/s that work allows on ``cores`` cores with none idle.

    ``seconds`` holds the wall seconds of each part of the loop (``collect``, ``td3``, ``vae``, ``refresh``).
    Collection counts one core per env collecting (``workers`` of them, each in its process; one env in the
    main process counts one core, its encode's second torch thread left out); each second of updates or
    refresh counts one core, which holds when the TD3 and VAE updates run in their concurrent lanes of one
    torch thread each (``one_thread_lanes``). Without those lanes an update may use more than one core, the
    count would be too low and the bound too high, so none is given (``None``, with the reason).
    """
    if not one_thread_lanes:
        return {
            "core_seconds": None,
            "frames_per_s_bound": None,
            "bound_note": "no bound: the updates did not run in one-thread concurrent lanes (vae.concurrent with "
            "the VAE trained), so their core-seconds are not known",
        }
    parts = {
        "collect": seconds["collect"] * min(workers, cores),
        "td3": seconds["td3"],
        "vae": seconds["vae"],
        "refresh": seconds.get("refresh", 0.0),
    }
    total = sum(parts.values())
    return {
        "core_seconds": {**{k: round(v, 1) for k, v in parts.items()}, "total": round(total, 1)},
        "cores": cores,
        "frames_per_s_bound": round(frames / (total / cores), 1) if total else None,
    }


def run(
    *,
    model: str,
    frames: int,
    init: int,
    utd_ratio: float,
    workers: int = 1,
    encode: str = "main",
    batch_size: int | None = None,
    compile: bool = False,
    frozen_vae: str | None = None,
    trunk: str | None = None,
) -> dict:
    with tempfile.TemporaryDirectory() as out:
        cfg = TrainConfig()
        cfg.model.name = model
        cfg.model.trunk = trunk
        cfg.output_dir = out
        cfg.collector.init_random_frames = init
        cfg.collector.total_frames = init + frames
        cfg.optim.utd_ratio = utd_ratio
        if batch_size is not None:
            cfg.replay_buffer.batch_size = batch_size
        cfg.collector.num_workers, cfg.collector.encode = workers, encode
        cfg.collector.frames_per_batch = 200 * workers if 200 % workers else 200
        cfg.vae.warmup_updates = 0
        cfg.eval.every_frames = 10**9
        cfg.eval.final_flights = 0
        cfg.checkpoint_every = 10**9
        cfg.logger.backend = "csv"
        cfg.progress = False
        cfg.optim.compile = compile
        if frozen_vae is not None:  # the whole-corridor recipes' VAE: fitted before RL, no VAE updates
            cfg.vae.init, cfg.vae.train = frozen_vae, False
        trainer = Trainer(cfg)
        compile_seconds = _compile(trainer) if compile else None
        trainer.run()
        c, t = trainer.counters, trainer.timing
        split = _collection_split(cfg, trainer.vae)
        trainer.close()
    loop = t.collect + t.td3 + t.vae + t.refresh
    fps = c.frames / c.train_seconds
    bound = core_bound(
        frames=c.frames,
        seconds={"collect": t.collect, "td3": t.td3, "vae": t.vae, "refresh": t.refresh},
        workers=workers,
        cores=len(os.sched_getaffinity(0)),
        one_thread_lanes=cfg.vae.concurrent and frozen_vae is None and c.vae_updates > 0,
    )
    if bound["frames_per_s_bound"]:
        bound["share_of_bound"] = round(fps / bound["frames_per_s_bound"], 3)
    return {
        "model": model,
        "torch_threads": torch.get_num_threads(),
        "frames": c.frames,
        "td3_updates": c.td3_updates,
        "vae_updates": c.vae_updates,
        "utd_ratio": utd_ratio,
        "batch_size": cfg.replay_buffer.batch_size,
        "num_workers": workers,
        "encode": encode,
        "compile": compile,
        "compile_seconds": compile_seconds,
        "trunk": resolve_trunk(model, trunk),
        "frozen_vae": frozen_vae,
        "env_frames_per_s": round(fps, 1),
        "td3_updates_per_s": round(c.td3_updates / t.td3, 1) if t.td3 else None,
        "vae_updates_per_s": round(c.vae_updates / t.vae, 2) if t.vae else None,
        "seconds": {"collect": round(t.collect, 1), "td3": round(t.td3, 1), "vae": round(t.vae, 1)},
        "share_of_loop": {k: round(v / loop, 3) for k, v in (("collect", t.collect), ("td3", t.td3), ("vae", t.vae))},
        "ms_per_td3_update": round(1e3 * t.td3 / c.td3_updates, 1) if c.td3_updates else None,
        "ms_per_vae_update": round(1e3 * t.vae / c.vae_updates, 1) if c.vae_updates else None,
        **split,
        **bound,
    }


def _compile(trainer: Trainer) -> float:
    """Run both compiled losses once, forward and backward, on a synthetic batch of the trainer's shapes (no
    optimizer step), so that the timed run is the steady state; the seconds that took.

    Once with this process's torch threads and once with ``LANE_THREADS``: with ``vae.concurrent`` the TD3
    updates run with that many beside the VAE's, and a compiled function is compiled anew for each thread
    count (dynamo guards on it)."""
    cfg = trainer.cfg
    batch = synthetic_batch(
        cfg.model.name, cfg.replay_buffer.batch_size, frames=cfg.model.frames, n_steps=cfg.optim.n_steps
    ).to(trainer.device)
    threads = torch.get_num_threads()
    t0 = time.perf_counter()
    try:
        for n in dict.fromkeys((threads, LANE_THREADS)):
            torch.set_num_threads(n)
            trainer.loss.value_loss(batch)[0].backward()
            trainer.loss.actor_loss(batch)[0].backward()
    finally:
        torch.set_num_threads(threads)
    for optimizer in trainer.optimizers.values():
        optimizer.zero_grad()
    return round(time.perf_counter() - t0, 1)


COMPARED = ("env_frames_per_s", "ms_per_td3_update", "ms_per_vae_update")
BOUND = ("frames_per_s_bound", "share_of_bound")  # printed by this checkout's runs only (an older one may lack them)
# of each run, where the run printed it
KEPT = (*COMPARED, "td3_updates", "vae_updates", "trunk", *BOUND, "core_seconds")


def _run_in(checkout: Path, options: dict) -> dict:
    """One benchmark run in a fresh process, importing the package from ``checkout``."""
    argv = [sys.executable, "-m", "torchrl_vaenav.bench", "train"]
    for name, value in options.items():
        if value is None or value is False:  # the checkout's own default (an older --ref may not know the option)
            continue
        argv.append(f"--{name.replace('_', '-')}")
        if value is not True:
            argv.append(str(value))
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    done = subprocess.run(argv, cwd=checkout, env=env, capture_output=True, text=True, check=False)
    if done.returncode:
        raise RuntimeError(f"the benchmark failed in {checkout}:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout[done.stdout.index("{") :])


def compare(ref: str, *, repeats: int = 3, this_only: dict | None = None, **options) -> dict:
    """``run(**options)`` from the reference checkout ``ref`` and from this one (with ``this_only`` added, e.g.
    ``compile``, ``frozen_vae`` or ``trunk``, which an older checkout does not have), alternating, ``repeats``
    times each; the medians of each figure and this checkout's ratio to the reference."""
    this_only = {k: v for k, v in (this_only or {}).items() if v is not None and v is not False}
    ref_dir, here = Path(ref).resolve(), Path(__file__).resolve().parents[2]
    if not (ref_dir / "torchrl_vaenav" / "bench").is_dir():
        raise ValueError(f"--ref {ref}: not a checkout of this project (no torchrl_vaenav/bench in it)")
    runs: dict[str, list[dict]] = {"ref": [], "this": []}
    for _ in range(repeats):
        runs["ref"].append(_run_in(ref_dir, options))
        runs["this"].append(_run_in(here, {**options, **this_only}))
    medians = {side: {k: _median([r.get(k) for r in rs]) for k in COMPARED} for side, rs in runs.items()}
    medians["this"].update({k: _median([r.get(k) for r in runs["this"]]) for k in BOUND})
    return {
        "model": options["model"],
        "ref": str(ref_dir),
        "this": str(here),
        "repeats": repeats,
        "this_only": this_only,
        "runs": {side: [{k: r[k] for k in KEPT if k in r} for r in rs] for side, rs in runs.items()},
        "median": medians,
        "speedup_env_frames_per_s": _ratio(medians["this"]["env_frames_per_s"], medians["ref"]["env_frames_per_s"]),
        "td3_update_ratio": _ratio(medians["ref"]["ms_per_td3_update"], medians["this"]["ms_per_td3_update"]),
        "vae_update_ratio": _ratio(medians["ref"]["ms_per_vae_update"], medians["this"]["ms_per_vae_update"]),
    }


def _median(values: list) -> float | None:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return round(a / b, 2) if a and b else None
