"""Re-encoding the states stored in a replay buffer with the current encoder.

Stored latents go stale as the VAE learns: a state written at frame 1,000 was encoded by the encoder
of frame 1,000. :func:`refresh_states` rebuilds ``state`` and ``("next", "state")`` of every stored
transition from the stored pixels (and IMU) with the current encoder, stacking frames exactly as
``make_transforms`` does. It relies on each env's transitions being stored in the order that env
produced them (what :func:`~torchrl_vaenav.training.train` writes), with ``is_init`` marking episode
starts and, when several envs collect, ``worker`` saying which env produced a transition. A
transition whose episode start was overwritten in a full circular buffer is padded with the oldest
frame of its env still stored.
"""

from __future__ import annotations

import torch
from torchrl.data import TensorDictReplayBuffer

from torchrl_vaenav import keys
from torchrl_vaenav.models.vae import Encoder

IS_INIT = "is_init"
WORKER = "worker"  # int64 [1]: which of the collector's envs produced the transition


@torch.no_grad()
def refresh_states(
    buffer: TensorDictReplayBuffer, encoder: Encoder, model: str, *, frames: int = 4, chunk: int = 512
) -> int:
    """Rewrite the stored states of ``buffer`` with ``encoder``; returns the number of transitions."""
    n = len(buffer)
    if n == 0:
        return 0
    storage = buffer.storage
    data = storage._storage  # the TensorDict behind LazyTensorStorage
    capacity = storage.max_size
    cursor = int(buffer._writer._cursor) % capacity if n == capacity else 0
    order = (torch.arange(n) + cursor) % capacity  # oldest first
    if WORKER in data.keys():
        # each env's transitions, oldest first, one env after the other
        worker = data[WORKER][order].reshape(n)
        order = order[torch.sort(worker, stable=True).indices]
        worker = data[WORKER][order].reshape(n)
    else:
        worker = torch.zeros(n, dtype=torch.int64)
    first_of_env = torch.ones(n, dtype=torch.bool)
    first_of_env[1:] = worker[1:] != worker[:-1]
    pixels = data[keys.PIXELS]
    device = next(encoder.parameters()).device
    latents = torch.cat(
        [encoder(pixels[order[i : i + chunk]].to(device))[0].to(pixels.device) for i in range(0, n, chunk)]
    )
    feature = torch.cat([latents, data[keys.IMU][order]], dim=-1) if model == "stm" else latents
    if model == "single":
        state = feature
    else:
        pos = torch.arange(n)
        is_start = data[IS_INIT][order].reshape(n) | first_of_env
        starts = torch.where(is_start, pos, torch.zeros_like(pos))
        starts = torch.cummax(starts, dim=0).values
        idx = torch.stack([torch.maximum(pos - (frames - 1 - k), starts) for k in range(frames)], dim=1)
        state = feature[idx]  # [n, frames, F]
    done = data["next", "done"][order].reshape(n)
    next_state = data["next", keys.STATE][order].clone()
    # within an episode of one env, the next state is the following state
    follows = torch.nonzero(~done[:-1] & ~first_of_env[1:]).flatten()
    next_state[follows] = state[follows + 1].to(next_state.dtype)
    data[keys.STATE][order] = state.to(data[keys.STATE].dtype)
    data["next", keys.STATE][order] = next_state
    return n
