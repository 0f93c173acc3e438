"""The replay buffer that TD3 and the VAE share: what it keeps, how a loss samples it, how its states are
re-encoded.

Each transition is stored once with its pixels and depth (depth as float16), the IMU and action, the
stored ``state`` and ``("next", "state")`` (for the VAE models; ``("next", "pixels")`` for mobilenet),
``is_init`` (episode starts) and ``worker`` (which collector env produced it). Everything goes through
the buffer's public API: the sampler draws indices, ``storage.get`` reads, ``write_count`` tells where a
full circular buffer writes next.

A buffer is checkpointed beside ``latest.pt`` by :func:`dump_buffer` (TorchRL's storage and writer dumps, in
a folder written atomically) and restored by :func:`load_buffer`, which checks the dump against the record
that ``latest.pt`` keeps of it before reading a byte of it, and reads it without unpickling.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import uuid
import warnings
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.data.postprocs import MultiStep
from torchrl.data.replay_buffers.storages import TensorStorage

from torchrl_vaenav import keys
from torchrl_vaenav.checkpoint import write_dir_atomic
from torchrl_vaenav.models import ModelSpec
from torchrl_vaenav.models.vae import Encoder
from torchrl_vaenav.transforms.mirror import mirrored

IS_INIT = "is_init"
WORKER = "worker"  # int64 [1]: which of the collector's envs produced the transition
DONE_KEYS = (("next", "reward"), ("next", "done"), ("next", "terminated"))


DUMP_PREFIX = "replay_buffer-"  # a buffer dump's folder: replay_buffer-<frames>-<random>, beside latest.pt
DUMP_RECORD_KEYS = ("dump", "frames", "length", "write_count", "capacity", "files")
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


# ------------------------------------------------------------------------------------------- checkpoint
class BufferDumpError(ValueError):
    """A buffer dump is missing, incomplete, damaged, or does not match its checkpoint or this buffer."""


def dump_buffer(buffer: TensorDictReplayBuffer, folder: str | os.PathLike, *, frames: int) -> dict:
    """Write the buffer's filled part and its writer's state into a new folder
    ``folder/replay_buffer-<frames>-<random>``, atomically (a temporary folder, fsynced, renamed); returns the
    record a checkpoint keeps of it.

    The storage is written by TorchRL's own ``TensorStorage.dumps`` (memory-mapped files, one per key, and
    JSON metadata) over the filled rows only: a buffer's full ``dumps`` writes all ``capacity`` rows (about
    64 KB each here) however few are filled. The writer's state (cursor, write count) is its own ``dumps``
    (JSON). The record names the folder and holds the frame count, length, write count, capacity and each
    file's SHA-256, so that :func:`load_buffer` takes only the dump its checkpoint was written with.
    """
    folder = Path(folder)
    name = f"{DUMP_PREFIX}{frames}-{uuid.uuid4().hex[:8]}"
    filled = stored(buffer) if len(buffer) else None

    def write(tmp: Path) -> None:
        if filled is not None:
            with warnings.catch_warnings():  # TorchRL asks for a last write position that a dump of rows needs not
                warnings.filterwarnings("ignore", message="last_cursor is None")
                TensorStorage(filled).dumps(tmp / "storage")
        buffer.writer.dumps(tmp / "writer")

    path = write_dir_atomic(folder / name, write)
    return {
        "dump": name,
        "frames": int(frames),
        "length": len(buffer),
        "write_count": int(buffer.write_count),
        "capacity": int(buffer.storage.max_size),
        "files": _digests(path),
    }


def load_buffer(buffer: TensorDictReplayBuffer, folder: str | os.PathLike, record, *, frames: int, keys) -> None:
    """Fill an empty ``buffer`` from the dump that ``record`` (from :func:`dump_buffer`, kept in a checkpoint at
    ``frames`` frames) names in ``folder``, its entries checked to be exactly ``keys``.

    Before anything is read, the dump's files must be exactly those of the record, each with its SHA-256;
    the storage is then read with ``TensorDict.load_memmap(allow_pickle=False)`` (memory-mapped tensors
    and JSON metadata; nothing is unpickled) and written through the buffer's ``extend``, and the writer's
    state with its own ``loads`` (JSON).

    Raises:
        BufferDumpError: the record is malformed or of another frame count, the dump is missing, incomplete,
            altered or damaged, or it does not fit this buffer (entries, capacity). The buffer is then left
            as it was only if the error came before the first write; callers start from a fresh one.
    """
    folder = Path(folder)
    if not isinstance(record, dict) or set(record) != set(DUMP_RECORD_KEYS):
        raise BufferDumpError(f"the checkpoint's replay buffer record is malformed: {record!r:.200}")
    name = record["dump"]
    if not (isinstance(name, str) and name.startswith(DUMP_PREFIX) and "/" not in name and "\\" not in name):
        raise BufferDumpError(f"the checkpoint names no replay buffer dump of ours: {name!r}")
    if record["frames"] != frames:
        raise BufferDumpError(
            f"replay buffer dump {name} was written at {record['frames']} frames, the checkpoint at {frames}"
        )
    if len(buffer):
        raise BufferDumpError(f"a buffer dump loads into an empty buffer; this one holds {len(buffer)} transitions")
    path = folder / name
    if not path.is_dir():
        raise BufferDumpError(f"replay buffer dump {path} does not exist")
    files = _digests(path)
    if set(files) != set(record["files"]):
        missing, extra = sorted(set(record["files"]) - set(files)), sorted(set(files) - set(record["files"]))
        raise BufferDumpError(f"replay buffer dump {path} is incomplete or altered: missing {missing}, extra {extra}")
    damaged = sorted(f for f in files if files[f] != record["files"][f])
    if damaged:
        raise BufferDumpError(f"replay buffer dump {path} is damaged: {damaged} no longer match their SHA-256")
    n, capacity = record["length"], buffer.storage.max_size
    wrapped = record["write_count"] != n
    if n > capacity or (wrapped and record["capacity"] != capacity):
        raise BufferDumpError(
            f"replay buffer dump {path} holds {n} transitions of a buffer of capacity {record['capacity']} "
            f"({'full' if wrapped else 'not full'}); this buffer's capacity is {capacity}"
        )
    if n:
        try:
            data = TensorDict.load_memmap(path / "storage", allow_pickle=False)
        except Exception as err:  # what the reader raises on a file it cannot read varies
            raise BufferDumpError(f"replay buffer dump {path} cannot be read: {err}") from None
        found = {k for k in data.keys(True, True)} - {"index"}
        expected = {k if isinstance(k, str) else tuple(k) for k in keys}
        if data.batch_size != torch.Size([n]) or found != expected:
            raise BufferDumpError(
                f"replay buffer dump {path} holds {sorted(map(str, found))} for {list(data.batch_size)} transitions; "
                f"this run stores {sorted(map(str, expected))} for {n}"
            )
        buffer.extend(data.exclude("index"))
    buffer.writer.loads(path / "writer")
    if len(buffer) != n or buffer.write_count != record["write_count"]:
        raise BufferDumpError(
            f"replay buffer dump {path} restored {len(buffer)} transitions and write count {buffer.write_count}, "
            f"its record says {n} and {record['write_count']}"
        )


def remove_dumps(folder: str | os.PathLike, *, keep) -> list[str]:
    """Delete the buffer dumps in ``folder`` not named in ``keep``, and temporary ones a kill left; returns
    the names deleted."""
    keep = set(keep)
    removed = []
    for path in Path(folder).glob(f"*{DUMP_PREFIX}*"):
        temporary = path.name.startswith(f".{DUMP_PREFIX}") and path.name.endswith(".tmp")
        if path.is_dir() and (temporary or (path.name.startswith(DUMP_PREFIX) and path.name not in keep)):
            shutil.rmtree(path)
            removed.append(path.name)
    return removed


def _digests(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder``, by path relative to it (``/``-separated); a link is refused."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in sorted(dirs + files):
            entry = Path(root) / name
            if entry.is_symlink():
                raise BufferDumpError(f"replay buffer dump {folder} holds a link ({entry}): not one of ours")
        for name in sorted(files):
            entry = Path(root) / name
            with open(entry, "rb") as f:
                out[entry.relative_to(folder).as_posix()] = hashlib.file_digest(f, "sha256").hexdigest()
    return out
