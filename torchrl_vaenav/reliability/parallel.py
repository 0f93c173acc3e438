"""A ``ParallelEnv`` worker killed mid-run: the next step must raise a clear error, not hang."""

from __future__ import annotations

import os
import signal
import time


def _make_env():
    from torchrl_vaenav.envs import CorridorEnv

    return CorridorEnv(width=32, height=16)


def killed_worker(workers: int = 2, victim: int = 1, timeout: float = 60.0) -> dict:
    """Kill worker ``victim`` of a running ``ParallelEnv`` with SIGKILL, then step: the error and its delay."""
    from torchrl.envs import ParallelEnv

    env = ParallelEnv(workers, _make_env)
    try:
        env.rollout(3)
        pid = env._workers[victim].pid
        os.kill(pid, signal.SIGKILL)
        t0 = time.monotonic()
        error = None
        while time.monotonic() - t0 < timeout:
            try:
                env.rand_step()
            except Exception as err:  # what the user sees
                error = f"{type(err).__name__}: {err}"
                break
        return {"workers": workers, "killed_pid": pid, "error": error, "seconds_to_error": time.monotonic() - t0}
    finally:
        try:
            env.close(raise_if_closed=False)
        except Exception:  # the dead worker cannot be closed cleanly; the others are shut down
            for w in env._workers:
                try:
                    w.kill()
                except ValueError:  # already closed
                    pass
