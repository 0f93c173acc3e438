"""The replay buffer that TD3 and the VAE share: what it keeps, how a loss samples it, how its states are
re-encoded.

Each transition is stored once with its pixels and depth (depth as float16), the IMU and action, the
stored ``state`` and ``("next", "state")`` (for the VAE models; ``("next", "pixels")`` for mobilenet),
``is_init`` (episode starts) and ``worker`` (which collector env produced it). Everything goes through
the buffer's public API: the sampler draws indices, ``storage.get`` reads, ``write_count`` tells where a
full circular buffer writes next.

A buffer is checkpointed beside ``latest.pt`` and restored by :mod:`~torchrl_vaenav.training.buffer_dump`
(:func:`dump_buffer`, :func:`load_buffer`, :func:`remove_dumps`; imported here too).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.data.postprocs import MultiStep

from torchrl_vaenav import keys
from torchrl_vaenav.models import ModelSpec
from torchrl_vaenav.models.vae import Encoder
from torchrl_vaenav.training.buffer_dump import (  # noqa: F401 - the buffer's checkpoint, imported with it
    DUMP_PREFIX,
    DUMP_RECORD_KEYS,
    BufferDumpError,
    dump_buffer,
    dump_bytes,
    load_buffer,
    remove_dumps,
)
from torchrl_vaenav.transforms.mirror import mirrored

IS_INIT = "is_init"
WORKER = "worker"  # int64 [1]: which of the collector's envs produced the transition
DONE_KEYS = (("next", "reward"), ("next", "done"), ("next", "terminated"))


STEPS = "steps_to_next_obs"  # MultiStep's output, which TorchRL's TD(0) target reads: gamma ** steps


def _mirror_keys(spec: ModelSpec, mirror: bool) -> list:
    return [mirrored(spec.state_key), ("next", mirrored(spec.state_key))] if mirror else []


def loss_keys(spec: ModelSpec, *, n_steps: int = 1, mirror: bool = False) -> list:
    """What TD3Loss reads from a sample (with n-step returns, also how many steps its next state lies ahead; with
    ``mirror``, the mirrored states that :func:`~torchrl_vaenav.transforms.mirror.mirror_share` swaps in)."""
    return [
        spec.state_key,
        keys.ACTION,
        ("next", spec.state_key),
        *DONE_KEYS,
        *([STEPS] if n_steps > 1 else []),
        *_mirror_keys(spec, mirror),
    ]


def n_step_returns(batch: TensorDictBase, *, gamma: float, n_steps: int) -> TensorDictBase:
    """TorchRL's :class:`~torchrl.data.postprocs.MultiStep` on a collector batch (time last): the reward becomes
    the discounted sum of up to ``n_steps`` rewards, ``("next", ...)`` the observation that many steps ahead
    (fewer at an episode's end or the batch's), and ``steps_to_next_obs`` says how many.

    MultiStep (torchrl 0.15) leaves ``("next", "done"/"terminated"/"truncated")`` at the first step of the
    window, so a window that ends its episode early would bootstrap from the terminal observation; they are
    set here to those of the window's last step.
    """
    out = MultiStep(gamma=gamma, n_steps=n_steps)(batch)
    last = torch.arange(batch.shape[-1]).expand(batch.shape) + out[STEPS].reshape(batch.shape) - 1
    for key in ("done", "terminated", "truncated"):
        if ("next", key) in batch.keys(True):
            flag = batch["next", key]
            out["next", key] = flag.reshape(batch.shape).gather(-1, last).reshape(flag.shape)
    return out


def buffer_keys(spec: ModelSpec, *, n_steps: int = 1, mirror: bool = False) -> list:
    """What the buffer keeps: pixels and depth once, the losses' inputs (with ``mirror``, the mirrored states
    too), episode starts, the worker."""
    common = [keys.PIXELS, keys.DEPTH, keys.IMU, keys.ACTION, IS_INIT, WORKER, *DONE_KEYS]
    if n_steps > 1:
        common.append(STEPS)
    if spec.features:
        return [*common, spec.state_key, ("next", spec.state_key), *_mirror_keys(spec, mirror)]
    return [*common, ("next", keys.PIXELS)]


def make_replay_buffer(capacity: int) -> TensorDictReplayBuffer:
    """A uniform buffer of ``capacity`` transitions in memory (no default batch size: TD3 and the VAE
    sample their own)."""
    return TensorDictReplayBuffer(storage=LazyTensorStorage(capacity))


def store(
    buffer: TensorDictReplayBuffer, batch: TensorDictBase, spec: ModelSpec, *, n_steps: int = 1, mirror: bool = False
) -> int:
    """Write a flat collector batch, keeping only :func:`buffer_keys`, depth as float16."""
    kept = batch.select(*buffer_keys(spec, n_steps=n_steps, mirror=mirror))
    kept[keys.DEPTH] = kept[keys.DEPTH].half()
    buffer.extend(kept)
    return kept.numel()


def sample_entries(
    buffer: TensorDictReplayBuffer, batch_size: int, entries: list, *, generator: torch.Generator | None = None
) -> TensorDictBase:
    """A uniform batch of only ``entries``: indices from the buffer's sampler, then a gather of those entries
    alone (a full row carries ~64 KB of pixels and depth that TD3 does not read).

    With ``generator``, the indices are the draw the buffer's uniform ``RandomSampler`` makes
    (``randint(len(buffer), (batch_size,))``), from that generator: a second consumer of the same buffer (the
    VAE beside TD3) then has random draws of its own.
    """
    if generator is None:
        index, _ = buffer.sampler.sample(buffer.storage, batch_size)
    else:
        if not isinstance(buffer.sampler, RandomSampler):
            raise ValueError(f"a generator draws uniform indices; this buffer samples with {type(buffer.sampler)}")
        index = torch.randint(len(buffer), (batch_size,), generator=generator)
    return buffer.storage.get(slice(None)).select(*entries)[index]


def stored(buffer: TensorDictReplayBuffer) -> TensorDictBase:
    """The filled part of the storage, as views (writing into its tensors writes into the buffer)."""
    return buffer.storage.get(slice(None))


@torch.no_grad()
def refresh_states(
    buffer: TensorDictReplayBuffer, encoder: Encoder, spec: ModelSpec, *, frames: int = 4, chunk: int = 512
) -> int:
    """Rewrite ``state`` and ``("next", "state")`` of every stored transition with ``encoder``.

    Stored latents go stale as the VAE learns: a state written at frame 1,000 was encoded by the encoder of
    frame 1,000. The state is rebuilt from the stored pixels (and IMU) as ``spec`` defines it (the same
    definition the env's transforms read). It relies on each env's transitions being stored in the order
    that env produced them, with ``is_init`` marking episode starts and ``worker`` saying which env produced
    a transition. A transition whose episode start was overwritten in a full circular buffer is padded with
    the oldest frame of its env still stored. Returns the number of transitions.
    """
    n = len(buffer)
    if n == 0 or not spec.features:
        return 0
    data = stored(buffer)
    capacity = buffer.storage.max_size
    cursor = buffer.write_count % capacity if n == capacity else 0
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
    entries = {keys.LATENT: latents}
    if spec.uses_imu:
        entries[keys.IMU] = data[keys.IMU][order]
    feature = torch.cat([entries[k] for k in spec.features], dim=-1)
    if spec.stacked:
        pos = torch.arange(n)
        is_start = data[IS_INIT][order].reshape(n) | first_of_env
        starts = torch.where(is_start, pos, torch.zeros_like(pos))
        starts = torch.cummax(starts, dim=0).values
        idx = torch.stack([torch.maximum(pos - (frames - 1 - k), starts) for k in range(frames)], dim=1)
        state = feature[idx]  # [n, frames, F], padded at episode starts as CatFrames pads
    else:
        state = feature
    key = spec.state_key
    done = data["next", "done"][order].reshape(n)
    next_state = data["next", key][order].clone()
    # within an episode of one env, the next state is the state `steps` transitions later (the following one
    # without n-step returns)
    steps = data[STEPS][order].reshape(n) if STEPS in data.keys() else torch.ones(n, dtype=torch.int64)
    ahead = torch.arange(n) + steps
    candidates = torch.nonzero(~done & (ahead < n)).flatten()
    follows = candidates[worker[ahead[candidates]] == worker[candidates]]
    next_state[follows] = state[ahead[follows]].to(next_state.dtype)
    data[key][order] = state.to(data[key].dtype)
    data["next", key][order] = next_state
    return n
