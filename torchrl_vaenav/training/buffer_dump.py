"""A replay buffer's checkpoint: the dump beside ``latest.pt``, written atomically and read back, and its
restore, which reads each file of the dump once, without following links or opening anything but plain
files, and uses only bytes whose SHA-256 is the one ``latest.pt`` records; nothing is unpickled.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import stat
import tempfile
import uuid
import warnings
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.storages import TensorStorage

from torchrl_vaenav.checkpoint import write_dir_atomic

DUMP_PREFIX = "replay_buffer-"  # a buffer dump's folder: replay_buffer-<frames>-<random>, beside latest.pt
DUMP_RECORD_KEYS = ("dump", "frames", "length", "write_count", "capacity", "files")


class BufferDumpError(ValueError):
    """A buffer dump is missing, incomplete, damaged, or does not match its checkpoint or this buffer."""


# the dtypes a dump's tensors may have (those a collector batch holds); anything else is refused
_INTS = (torch.uint8, torch.int8, torch.int16, torch.int32, torch.int64)
_DTYPES = {str(d): d for d in (torch.bool, *_INTS, torch.float16, torch.bfloat16, torch.float32, torch.float64)}
_META = "meta.json"  # tensordict's memmap layout: one per (nested) TensorDict, naming its entries
_RESERVED = {"shape", "device", "_type", "_format_version", "_class"}  # meta.json's own fields
_SMALL = 1 << 24  # JSON and writer files are read whole: refused above 16 MiB
_CHUNK = 1 << 24  # tensors are read and hashed in chunks of 16 MiB


def dump_buffer(buffer: TensorDictReplayBuffer, folder: str | os.PathLike, *, frames: int) -> dict:
    """Write the buffer's filled part and its writer's state into a new folder
    ``folder/replay_buffer-<frames>-<random>``, atomically (a temporary folder, fsynced, renamed), read it
    back and check it; returns the record a checkpoint keeps of it.

    The storage is written by TorchRL's own ``TensorStorage.dumps`` (memory-mapped files, one per key, and
    JSON metadata) over the filled rows only: a buffer's full ``dumps`` writes all ``capacity`` rows (about
    64 KB each here) however few are filled. The writer's state (cursor, write count) is its own ``dumps``
    (JSON). Once renamed, the folder is read back as :func:`load_buffer` reads it (every file a plain file,
    each tensor of the size its metadata gives, the entries and length those of ``buffer``); the record names
    the folder and holds the frame count, length, write count, capacity and each file's SHA-256 as read back,
    so that :func:`load_buffer` takes only the dump its checkpoint was written with.

    Raises:
        BufferDumpError: the folder does not read back as the buffer that was dumped (it is then deleted).
    """
    folder = Path(folder)
    name = f"{DUMP_PREFIX}{frames}-{uuid.uuid4().hex[:8]}"
    filled = buffer.storage.get(slice(None)) if len(buffer) else None  # the filled rows

    def write(tmp: Path) -> None:
        if filled is not None:
            with warnings.catch_warnings():  # TorchRL asks for a last write position that a dump of rows needs not
                warnings.filterwarnings("ignore", message="last_cursor is None")
                TensorStorage(filled).dumps(tmp / "storage")
        buffer.writer.dumps(tmp / "writer")

    path = write_dir_atomic(folder / name, write)
    try:
        files = _listing(path)
        digests, _, entries, n = _read_dump(path, files, load=False)
        expected = set() if filled is None else {_key(k) for k in filled.keys(True, True)} - {"index"}
        if n != len(buffer) or entries != expected:
            raise BufferDumpError(
                f"replay buffer dump {path} reads back as {sorted(map(str, entries))} for {n} transitions, "
                f"not the buffer's {sorted(map(str, expected))} for {len(buffer)}"
            )
    except BaseException:
        shutil.rmtree(path, ignore_errors=True)
        raise
    return {
        "dump": name,
        "frames": int(frames),
        "length": len(buffer),
        "write_count": int(buffer.write_count),
        "capacity": int(buffer.storage.max_size),
        "files": digests,
    }


def load_buffer(buffer: TensorDictReplayBuffer, folder: str | os.PathLike, record, *, frames: int, keys) -> None:
    """Fill an empty ``buffer`` from the dump that ``record`` (from :func:`dump_buffer`, kept in a checkpoint at
    ``frames`` frames) names in ``folder``, its entries checked to be exactly ``keys``.

    The dump must be a folder (not a link to one) holding plain folders and files only (no link, FIFO or
    device: nothing is opened that could block or lead elsewhere), exactly the files of the record. Each file
    is read once, into memory, and what is used is what was hashed: every file's SHA-256 must be the record's,
    the tensors are built from the metadata's shapes and dtypes (plain tensors only: nothing is unpickled)
    and written through the buffer's ``extend``, and the writer's state is read by its own ``loads`` from the
    checked bytes. A file changed on disk after it was read changes nothing.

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
    files = _listing(path)
    if set(files) != set(record["files"]):
        missing, extra = sorted(set(record["files"]) - set(files)), sorted(set(files) - set(record["files"]))
        raise BufferDumpError(f"replay buffer dump {path} is incomplete or altered: missing {missing}, extra {extra}")
    n, capacity = record["length"], buffer.storage.max_size
    wrapped = record["write_count"] != n
    if n > capacity or (wrapped and record["capacity"] != capacity):
        raise BufferDumpError(
            f"replay buffer dump {path} holds {n} transitions of a buffer of capacity {record['capacity']} "
            f"({'full' if wrapped else 'not full'}); this buffer's capacity is {capacity}"
        )
    _, contents, found, length = _read_dump(path, files, load=True, digests=record["files"])
    expected = {_key(k) for k in keys} if n else set()
    if length != n or found != expected:
        raise BufferDumpError(
            f"replay buffer dump {path} holds {sorted(map(str, found))} for {length} transitions; "
            f"this run stores {sorted(map(str, expected))} for {n}"
        )
    if n:
        buffer.extend(contents["storage"].exclude("index"))
    with tempfile.TemporaryDirectory() as tmp:  # the writer's own loads, of the bytes that were checked
        for rel, data in contents["writer"].items():
            target = Path(tmp, rel)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        buffer.writer.loads(Path(tmp, "writer"))
    if len(buffer) != n or buffer.write_count != record["write_count"]:
        raise BufferDumpError(
            f"replay buffer dump {path} restored {len(buffer)} transitions and write count {buffer.write_count}, "
            f"its record says {n} and {record['write_count']}"
        )


def remove_dumps(folder: str | os.PathLike, *, keep) -> list[str]:
    """Delete the buffer dumps in ``folder`` not named in ``keep``, and temporary ones a kill left; returns
    the names deleted. A link of a dump's name is removed itself; what it points to is left alone."""
    keep = set(keep)
    removed = []
    for path in sorted(Path(folder).glob(f"*{DUMP_PREFIX}*")):
        temporary = path.name.startswith(f".{DUMP_PREFIX}") and path.name.endswith(".tmp")
        if not (temporary or (path.name.startswith(DUMP_PREFIX) and path.name not in keep)):
            continue
        if path.is_symlink():
            path.unlink()
        elif path.is_dir():
            shutil.rmtree(path)
        else:
            continue
        removed.append(path.name)
    return removed


def dump_bytes(path: str | os.PathLike) -> int:
    """Disk space under ``path`` (bytes, as ``du`` counts it: allocated blocks, each file once, links not
    followed); 0 when it does not exist."""
    seen, total = set(), 0
    for root, dirs, files in os.walk(path):
        for name in dirs + files:
            st = os.lstat(os.path.join(root, name))
            if (st.st_dev, st.st_ino) not in seen:
                seen.add((st.st_dev, st.st_ino))
                total += st.st_blocks * 512
    return total


def _key(key) -> str | tuple:
    return key if isinstance(key, str) else tuple(key)


def _listing(path: Path) -> list[str]:
    """The files under a dump folder, by path relative to it (``/``-separated), without following a link or
    opening anything: the folder itself and everything in it must be plain folders and files."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        raise BufferDumpError(f"replay buffer dump {path} does not exist") from None
    if stat.S_ISLNK(st.st_mode):
        raise BufferDumpError(f"replay buffer dump {path} is a link, not a folder: not one of ours")
    if not stat.S_ISDIR(st.st_mode):
        raise BufferDumpError(f"replay buffer dump {path} is not a folder")
    out, todo = [], [path]
    while todo:
        with os.scandir(todo.pop()) as entries:
            for entry in entries:
                if entry.is_dir(follow_symlinks=False):
                    todo.append(Path(entry.path))
                elif entry.is_file(follow_symlinks=False):
                    out.append(Path(entry.path).relative_to(path).as_posix())
                else:
                    what = "a link" if entry.is_symlink() else "not a plain file"
                    raise BufferDumpError(
                        f"replay buffer dump {path} holds {Path(entry.path).relative_to(path)}, {what}: not one of ours"
                    )
    return sorted(out)


def _read(path: Path, *, into: torch.Tensor | None = None, size: int | None = None) -> tuple[str, bytes | None]:
    """Read a plain file once (never following a link, never blocking on a FIFO) and hash what was read.

    ``into`` (a uint8 tensor): the file fills it and must be exactly its size; ``size``: the file is hashed
    in chunks and must be exactly ``size`` bytes; neither: the file (at most 16 MiB) is returned as bytes.
    Returns the SHA-256 and the bytes (neither ``into`` nor ``size``) or ``None``.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as err:
        raise BufferDumpError(f"replay buffer dump file {path} cannot be opened: {err}") from None
    with os.fdopen(fd, "rb", buffering=0) as f:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise BufferDumpError(f"replay buffer dump file {path} is not a plain file")
        digest = hashlib.sha256()
        if into is None and size is None:
            data = f.read(_SMALL + 1)
            if len(data) > _SMALL:
                raise BufferDumpError(f"replay buffer dump file {path} is larger than {_SMALL} bytes")
            digest.update(data)
            return digest.hexdigest(), data
        if into is None:
            into, expected, wrap = torch.empty(min(size, _CHUNK), dtype=torch.uint8), size, True
        else:
            expected, wrap = into.numel(), False
        view, done = memoryview(into.numpy()), 0
        while True:
            window = view if wrap else view[done : done + _CHUNK]
            got = f.readinto(window) if len(window) else 0
            if not got:
                break
            digest.update(window[:got])
            done += got
        if done != expected or f.read(1):
            raise BufferDumpError(f"replay buffer dump file {path} is not the {expected} bytes its metadata says")
        return digest.hexdigest(), None


def _read_dump(path: Path, files: list[str], *, load: bool, digests: dict | None = None):
    """Read every file of a dump once (see :func:`load_buffer`); returns the SHA-256 by file, the contents
    (``{"storage": TensorDict or None, "writer": {relative path: bytes}}``, tensors only with ``load``), the
    storage's entries and its length. With ``digests``, a file whose SHA-256 differs is refused."""
    out: dict[str, str] = {}
    small = {f: None for f in files if not f.endswith(".memmap") or f.startswith("writer/")}
    for rel in small:
        out[rel], small[rel] = _read(path / rel)

    def damaged() -> list[str]:
        return sorted(f for f in out if digests is not None and out[f] != digests.get(f))

    if damaged():
        raise BufferDumpError(f"replay buffer dump {path} is damaged: {damaged()} no longer match their SHA-256")
    tensors: dict = {}
    entries: set = set()

    def walk(prefix: str, key: tuple) -> dict:
        meta_file = f"{prefix}{_META}"
        if meta_file not in small:
            raise BufferDumpError(f"replay buffer dump {path} cannot be read: {meta_file} is missing")
        try:
            meta = json.loads(small[meta_file])
        except ValueError as err:
            raise BufferDumpError(f"replay buffer dump {path} cannot be read: {meta_file}: {err}") from None
        if not isinstance(meta, dict) or meta.get("_class") != "tensordict:TensorDict":
            raise BufferDumpError(f"replay buffer dump {path} cannot be read: {meta_file} is not a plain TensorDict's")
        level = {}
        for name, entry in meta.items():
            if name in _RESERVED:
                continue
            if not isinstance(entry, dict):
                raise BufferDumpError(f"replay buffer dump {path} cannot be read: {meta_file} entry {name!r}")
            if entry.get("type") == "TensorDict" and set(entry) == {"type"}:
                level[name] = walk(f"{prefix}{name}/", (*key, name))
                continue
            shape, dtype = entry.get("shape"), _DTYPES.get(entry.get("dtype"))
            plain = entry.get("is_nested") is False and entry.get("device") == "cpu" and dtype is not None
            if not (plain and isinstance(shape, list) and all(isinstance(d, int) and d >= 0 for d in shape)):
                raise BufferDumpError(
                    f"replay buffer dump {path} cannot be read: entry {'/'.join((*key, name))!r} is not a plain tensor"
                )
            rel = f"{prefix}{name}.memmap"
            tensors[rel] = (level, name, shape, dtype)
            entries.add(name if not key else (*key, name))
        return level

    storage = None
    length = 0
    if any(f.startswith("storage/") for f in files):
        root = walk("storage/", ())
        try:
            length = json.loads(small["storage/meta.json"])["shape"][0]
        except (ValueError, KeyError, IndexError, TypeError):
            raise BufferDumpError(
                f"replay buffer dump {path} cannot be read: storage/meta.json gives no length"
            ) from None
        unnamed = sorted(set(files) - set(small) - set(tensors))
        if unnamed or any(f not in files for f in tensors):
            missing = sorted(f for f in tensors if f not in files)
            raise BufferDumpError(
                f"replay buffer dump {path} cannot be read: files {unnamed} are not in its metadata, {missing} missing"
            )
        for rel, (level, name, shape, dtype) in tensors.items():
            nbytes = math.prod(shape) * dtype.itemsize
            if load:
                raw = torch.empty(nbytes, dtype=torch.uint8)
                out[rel], _ = _read(path / rel, into=raw)
                level[name] = raw.view(dtype).reshape(shape)
            else:
                out[rel], _ = _read(path / rel, size=nbytes)
        if damaged():
            raise BufferDumpError(f"replay buffer dump {path} is damaged: {damaged()} no longer match their SHA-256")
        if load:
            try:
                storage = TensorDict(root, batch_size=[length])
            except (RuntimeError, ValueError) as err:
                raise BufferDumpError(f"replay buffer dump {path} cannot be read: {err}") from None
        entries -= {"index"}
    writer = {rel: data for rel, data in small.items() if rel.startswith("writer/")}
    return out, {"storage": storage, "writer": writer}, entries, length


def _digests(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under a dump ``folder``, by path relative to it (``/``-separated); a link or
    anything but a plain file is refused, and nothing is opened that could block."""
    return {rel: _read(folder / rel)[0] for rel in _listing(Path(folder))}
