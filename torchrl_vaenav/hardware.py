"""What machine produced a result: written beside every run and benchmark, printed under every figure."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def describe() -> dict:
    """CPU model and cores, and the CUDA device torch sees (``None`` without one)."""
    import torch

    cuda = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {
        "cpu": _cpu_model(),
        "cpu_cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "cuda": cuda,
        "torch": torch.__version__,
        "python": platform.python_version(),
    }


def label(info: dict | None) -> str:
    """One line for a figure or table: ``2-core Intel Xeon ..., 1 torch thread, CPU only`` or ``..., NVIDIA H100``.

    The torch thread count is left out where it was not recorded.
    """
    if not info:
        return "hardware not recorded"
    device = info.get("cuda") or "CPU only"
    threads = info.get("torch_threads")
    threads = f"{threads} torch thread{'s' if threads != 1 else ''}, " if threads else ""
    return f"{info.get('cpu_cores', '?')}-core {info.get('cpu', '?')}, {threads}{device}"
