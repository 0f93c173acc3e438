"""Environment throughput: bare TinyRenderer frames, ``CorridorEnv`` in one process, with two worker
processes (TorchRL's ``MultiSyncCollector`` and ``ParallelEnv``), and memory over a long run.

Every env flies the same recorded reference flight (train layout, no start jitter), so episodes last
the whole corridor and each step renders one 178 x 72 RGB + depth frame, as the bare renderer does.
"""

from __future__ import annotations

import gc
import os
import resource
import time

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import EnvCreator, ParallelEnv

from torchrl_vaenav import keys
from torchrl_vaenav.envs import CorridorEnv
from torchrl_vaenav.sim import CorridorSim, ReferencePolicy


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def record_flight(**sim_kwargs) -> tuple[np.ndarray, list[np.ndarray]]:
    """Actions and UAV positions of one reference flight."""
    sim = CorridorSim(start_jitter=0.0, **sim_kwargs)
    policy = ReferencePolicy()
    sim.reset(seed=0)
    actions, positions = [], []
    while not sim.done:
        actions.append(policy(sim))
        sim.step(actions[-1])
        positions.append(sim.position)
    assert sim.events.success, "the recorded reference flight must succeed"
    sim.close()
    return np.stack(actions), positions


def bare_render_rate(positions, repeats: int, **sim_kwargs) -> float:
    """Frames/s of the same camera rendering the same scene along the flight, nothing else."""
    sim = CorridorSim(start_jitter=0.0, **sim_kwargs)
    camera = sim._camera
    t0 = time.perf_counter()
    for _ in range(repeats):
        for q in positions:
            camera.render(q)
    rate = repeats * len(positions) / (time.perf_counter() - t0)
    sim.close()
    return rate


def env_rate(env, actions: np.ndarray, steps: int) -> float:
    """Steps/s of ``env.step_and_maybe_reset`` (what collectors call) replaying ``actions``."""
    batch = env.batch_size
    plan = torch.as_tensor(actions).expand(*batch, *actions.shape) if batch else torch.as_tensor(actions)
    td = env.reset()
    done = 0
    t0 = time.perf_counter()
    i = 0
    while done < steps:
        td["action"] = plan[..., i % len(actions), :]
        _, td = env.step_and_maybe_reset(td)
        i += 1
        if i % len(actions) == 0:
            td = env.reset()
        done += max(1, batch.numel())
    return done / (time.perf_counter() - t0)


def _make_env(**kwargs):
    return CorridorEnv(start_jitter=0.0, **kwargs)


class ReplayActions(nn.Module):
    """Replays a recorded flight: the action of step ``round(distance / metres_per_step)``."""

    def __init__(self, actions: np.ndarray, metres_per_step: float) -> None:
        super().__init__()
        self.register_buffer("actions", torch.as_tensor(actions, dtype=torch.float32))
        self.metres_per_step = metres_per_step

    def forward(self, distance: torch.Tensor) -> torch.Tensor:
        idx = torch.round(distance / self.metres_per_step).long().clamp(0, len(self.actions) - 1)
        return self.actions[idx.squeeze(-1)]


def collector_rate(actions: np.ndarray, steps: int, workers: int) -> float:
    """Frames/s of a TorchRL collector: ``Collector`` for 1 worker, ``MultiSyncCollector`` above."""
    policy = TensorDictModule(ReplayActions(actions, 0.2), in_keys=[keys.DISTANCE], out_keys=[keys.ACTION])
    make = EnvCreator(_make_env)
    batch = 200
    common = {"frames_per_batch": batch, "total_frames": steps + batch, "auto_register_policy_transforms": False}
    if workers == 1:
        collector = Collector(make, policy, **common)
    else:
        collector = MultiSyncCollector([make] * workers, policy, **common)
    frames, t0 = 0, None
    for i, data in enumerate(collector):
        if i == 0:  # the first batch includes the workers' start-up
            t0 = time.perf_counter()
        else:
            frames += data.numel()
    rate = frames / (time.perf_counter() - t0)
    collector.shutdown()
    return rate


def run(*, steps: int = 3000, soak_steps: int = 20000, workers: int = 2) -> dict:
    actions, positions = record_flight()
    bare = bare_render_rate(positions, repeats=max(1, steps // len(positions)))
    env = _make_env(seed=0)
    single = env_rate(env, actions, steps)
    rss_before = _rss_mb()
    soak_start = time.perf_counter()
    warmup = max(1, soak_steps // 10)
    half = env_rate(env, actions, warmup)
    gc.collect()
    rss_warm = _rss_mb()
    trace = [(0, round(rss_before, 1)), (warmup, round(rss_warm, 1))]  # (soak steps, RSS MB)
    chunk = max(1, (soak_steps - warmup) // 90)  # about 100 samples in all
    done = warmup
    while done < soak_steps:
        n = min(chunk, soak_steps - done)
        env_rate(env, actions, n)
        done += n
        trace.append((done, round(_rss_mb(), 1)))
    gc.collect()
    rss_end = _rss_mb()
    soak_s = time.perf_counter() - soak_start
    env.close()
    penv = ParallelEnv(workers, EnvCreator(_make_env))
    penv.set_seed(0)
    parallel = env_rate(penv, actions, steps)
    penv.close()
    coll_1 = collector_rate(actions, steps, 1)
    coll_n = collector_rate(actions, steps, workers)
    return {
        "machine": f"{os.cpu_count()} CPU cores",
        "image": "178 x 72 RGB + depth, TinyRenderer",
        "bare_render_fps": round(bare, 1),
        "env_steps_per_s_1_process": round(single, 1),
        "env_vs_bare_render": round(single / bare, 3),
        "collector_frames_per_s_1_process": round(coll_1, 1),
        f"multisync_collector_frames_per_s_{workers}_workers": round(coll_n, 1),
        f"multisync_speedup_{workers}_workers": round(coll_n / coll_1, 2),
        f"parallel_env_steps_per_s_{workers}_workers": round(parallel, 1),
        f"parallel_env_speedup_{workers}_workers": round(parallel / single, 2),
        "soak_steps": soak_steps,
        "soak_steps_per_s": round(soak_steps / soak_s, 1),
        "soak_first_tenth_steps_per_s": round(half, 1),
        "rss_mb_before_soak": round(rss_before, 1),
        "rss_mb_after_warmup": round(rss_warm, 1),
        "rss_mb_after_soak": round(rss_end, 1),
        "rss_growth_after_warmup_pct": round(100 * (rss_end - rss_warm) / rss_warm, 2),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "rss_trace_steps_mb": trace,
    }


def soak_figure(result: dict, path) -> object:
    """The env soak's resident memory over its steps (``rss_trace_steps_mb`` of :func:`run`), with the warm-up
    marked and the growth after it in the title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchrl_vaenav.checkpoint import atomic_write

    steps, mb = zip(*result["rss_trace_steps_mb"], strict=True)
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(steps, mb, marker=".", ms=3)
    ax.axvline(result["soak_steps"] // 10, color="0.6", ls="--", lw=1, label="end of the warm-up (a tenth)")
    ax.set_xlabel("env steps of the soak (one CorridorEnv, replayed flights)")
    ax.set_ylabel("resident memory (MB)")
    ax.set_ylim(0, max(mb) * 1.15)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(
        f"{result['soak_steps']:,} env steps: {result['rss_growth_after_warmup_pct']:+.2f}% RSS after the warm-up "
        f"({result['machine']}, {result.get('date', '')})",
        fontsize=9,
    )
    fig.tight_layout()
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110))
    finally:
        plt.close(fig)
