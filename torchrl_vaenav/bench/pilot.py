"""Decision latency of the :class:`~torchrl_vaenav.deploy.Pilot` per control tick, per backend."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from torchrl_vaenav.deploy import Pilot, export_onnx, export_program
from torchrl_vaenav.sim import CorridorSim, ReferencePolicy


def _frames(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Real camera frames and IMU readings of scripted flights (rendering is not timed)."""
    sim, policy, out = CorridorSim(seed=0), ReferencePolicy(), []
    try:
        obs = sim.reset(seed=0)
        while len(out) < n:
            out.append((obs.pixels, obs.imu))
            obs = sim.step(policy(sim))[0]
            if sim.done:
                obs = sim.reset()
    finally:
        sim.close()
    return out


def run(*, checkpoint: str, ticks: int = 1000, threads: int = 1) -> dict:
    torch.set_num_threads(threads)
    frames = _frames(ticks)
    with tempfile.TemporaryDirectory() as tmp:
        pilots = {
            "torch (checkpoint)": Pilot.from_checkpoint(checkpoint),
            "onnxruntime": Pilot.from_onnx(export_onnx(checkpoint, Path(tmp) / "p.onnx"), threads=threads),
            "torch.export": Pilot.from_program(export_program(checkpoint, Path(tmp) / "p.pt2")),
        }
        result = {"checkpoint": str(checkpoint), "model": pilots["onnxruntime"].spec.model, "ticks": ticks}
        result["threads"] = threads
        for name, pilot in pilots.items():
            pilot.reset()
            for frame, imu in frames[:20]:  # warm-up
                pilot(frame, imu)
            pilot.reset()
            times = []
            for frame, imu in frames:
                t = time.perf_counter()
                pilot(frame, imu)
                times.append(time.perf_counter() - t)
            ms = 1e3 * np.array(times)
            result[name] = {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95))}
    return result
