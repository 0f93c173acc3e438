"""Checkpoints written atomically and durably, read without unpickling arbitrary objects, and checked.

A checkpoint is a ``torch.save`` of a dict holding only tensors, numbers, strings, lists and dicts;
it is written to a temporary file in the same folder, flushed to disk and renamed over the target, and the
folder is flushed after the rename, so a crash leaves either the old file or the new one, never half of
one, and a power cut after :func:`save_checkpoint` returns does not lose the rename. Loading uses
``torch.load(weights_only=True)``, which refuses any other object.

Each checkpoint (format version 2) carries ``sha256``: a SHA-256 digest of everything else in it (every
key, number and string, and every tensor's dtype, shape and bytes), recomputed on load, so a flipped bit
in the weights, which ``torch.load`` itself does not notice, raises :class:`CheckpointError`. Version 1
checkpoints (written before the digest existed) carry none and load unchecked; a version 2 file without
one is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import shutil
import struct
from pathlib import Path

import torch

FORMAT = "torchrl_vaenav-checkpoint"
VERSION = 2
DIGEST_KEY = "sha256"


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupt, truncated, foreign or of another model."""


def _fsync_dir(folder: Path) -> None:
    """Flush a folder's entries (a rename) to disk; a no-op where folders cannot be opened (Windows)."""
    if not hasattr(os, "O_DIRECTORY"):
        return
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# as tempfile.mkstemp opens its files (a new file, never one that was there, nor a link), but with a plain open()'s
# mode: 0o666 less the umask, which the kernel applies (mkstemp's files are 0o600 whatever the umask, so a run's
# checkpoints and logs were unreadable to the user's group). The umask is never read here: reading it means
# setting it, which would race with other threads creating files
_NEW_FILE = os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)


def _create_new(folder: Path, prefix: str, suffix: str, create):
    """``create(name)`` for a new name ``<folder>/<prefix><random><suffix>`` (another is drawn while one is
    taken): ``(what create returned, name)``."""
    for _ in range(100):
        name = os.path.join(folder, f"{prefix}{secrets.token_hex(6)}{suffix}")
        try:
            return create(name), name
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name {prefix}*{suffix} in {folder} after 100 tries")


def _new_temp_file(folder: Path, prefix: str, suffix: str) -> tuple[int, str]:
    """A new file (its descriptor and name) with the mode ``open(name, "w")`` would give it."""
    return _create_new(folder, prefix, suffix, lambda name: os.open(name, _NEW_FILE, 0o666))


def _new_temp_dir(folder: Path, prefix: str, suffix: str) -> str:
    """A new folder with the mode ``os.mkdir`` gives (0o777 less the umask; not ``tempfile.mkdtemp``'s 0o700)."""
    return _create_new(folder, prefix, suffix, lambda name: os.mkdir(name, 0o777))[1]


def atomic_write(path: str | os.PathLike, write) -> Path:
    """Write a file atomically with a writer that takes a path: ``write(tmp)`` writes a temporary file
    beside ``path`` (same suffix, for writers that check it), which is fsynced and renamed over ``path``;
    the folder is fsynced after the rename. The file gets the mode ``open()`` would give it (0o666 less the
    umask)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _new_temp_file(path.parent, f".{path.stem}.", f".tmp{path.suffix}")
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    _fsync_dir(path.parent)
    return path


def link_atomic(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """Make ``dst`` the file ``src`` is now, atomically and durably: a hard link beside ``dst`` renamed over it,
    then an fsync of the folder; on a file system without hard links, a copy through :func:`atomic_write`
    (fsynced before its rename). ``src`` and ``dst`` share a folder."""
    src, dst = Path(src), Path(dst)
    tmp = dst.with_name(f".{dst.name}.link.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        return atomic_write(dst, lambda copy: shutil.copyfile(src, copy))
    os.replace(tmp, dst)
    _fsync_dir(dst.parent)
    return dst


def _fsync_tree(folder: Path) -> None:
    """Flush every file under ``folder``, then every folder bottom-up (their entries), to disk."""
    for root, dirs, files in os.walk(folder, topdown=False):
        for name in files:
            with open(os.path.join(root, name), "rb") as f:
                os.fsync(f.fileno())
        for name in dirs:
            _fsync_dir(Path(root) / name)
    _fsync_dir(folder)


def write_dir_atomic(path: str | os.PathLike, write) -> Path:
    """Write a folder atomically: ``write(tmp)`` fills a new temporary folder beside ``path``
    (``.<name>.<random>.tmp``), every file and folder in it is fsynced, it is renamed to ``path`` and the
    parent folder is fsynced. Readers see no folder at ``path`` or the whole of it; a kill leaves at most the
    temporary folder. ``path`` must not exist yet (a folder cannot be renamed over a full one atomically)."""
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path} already exists: write_dir_atomic writes a new folder")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(_new_temp_dir(path.parent, f".{path.name}.", ".tmp"))
    try:
        write(tmp)
        _fsync_tree(tmp)
        os.rename(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _fsync_dir(path.parent)
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically: a temporary file in the same folder, fsync,
    ``os.replace``, then an fsync of the folder. Readers see the old file or the whole new one."""
    if not isinstance(text, str):
        raise TypeError(f"write_text_atomic writes a str, got {type(text).__name__}")
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8", newline=""))


def write_json_atomic(path: str | os.PathLike, data, *, default=None) -> Path:
    """Write ``data`` as JSON (indented by 2) with :func:`write_text_atomic`. Only valid JSON is written:
    a NaN or an infinity (which ``json.dumps`` would write as ``NaN`` / ``Infinity``, and which ``jq`` and
    JavaScript refuse) raises ValueError naming ``path``, and nothing is written; callers map the values that
    can be non-finite to ``null`` first. ``default``: as ``json.dumps``'s (e.g. ``str`` for paths)."""
    try:
        text = json.dumps(data, indent=2, default=default, allow_nan=False)
    except ValueError as err:  # json's "Out of range float values are not JSON compliant"
        raise ValueError(f"{path} not written: its data holds a NaN or an infinity, not JSON ({err})") from None
    return write_text_atomic(path, text)


def _feed(h, value) -> None:
    """Hash ``value`` with its type, so that e.g. ``1``, ``1.0``, ``True`` and ``"1"`` differ."""
    if isinstance(value, torch.Tensor):
        t = value.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{list(t.shape)}".encode())
        h.update(t.flatten().view(torch.uint8).numpy().tobytes())
    elif isinstance(value, dict):
        h.update(f"D{len(value)}".encode())
        for k, v in value.items():
            _feed(h, k)
            _feed(h, v)
    elif isinstance(value, list | tuple):
        h.update(f"{type(value).__name__}{len(value)}".encode())
        for v in value:
            _feed(h, v)
    elif isinstance(value, bool) or value is None:
        h.update(f"{value!r};".encode())
    elif isinstance(value, int):
        h.update(f"i{value};".encode())
    elif isinstance(value, float):
        h.update(b"f" + struct.pack("<d", value))
    elif isinstance(value, str):
        data = value.encode("utf-8", "surrogatepass")
        h.update(f"s{len(data)}:".encode() + data)
    elif isinstance(value, bytes):
        h.update(f"b{len(value)}:".encode() + value)
    else:  # torch.dtype, torch.device and the like: what weights_only lets through
        h.update(f"o{type(value).__name__}:{value!r};".encode())


def payload_digest(data: dict) -> str:
    """The SHA-256 (hex) of a checkpoint dict's content, its ``sha256`` entry left out."""
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in data.items() if k != DIGEST_KEY})
    return h.hexdigest()


def save_checkpoint(path: str | os.PathLike, payload: dict, *, kind: str) -> Path:
    """Write ``payload`` (tensors and plain data) to ``path`` atomically and durably, tagged with ``kind``
    and its SHA-256 digest."""
    path = Path(path)
    if DIGEST_KEY in payload:
        raise ValueError(f"a checkpoint payload cannot hold the reserved key {DIGEST_KEY!r}")
    data = {"format": FORMAT, "version": VERSION, "kind": kind, **payload}
    data[DIGEST_KEY] = payload_digest(data)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _new_temp_file(path.parent, f".{path.name}.", ".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(data, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)
    return path


def load_checkpoint(path: str | os.PathLike, *, kind: str) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint` for ``kind`` and check its digest.

    Returns the payload with ``format``, ``version``, ``kind`` and ``sha256`` (when present).

    Raises:
        CheckpointError: the file is missing, unreadable, not one of ours, damaged (its content no longer
            matches its digest), or of another kind.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated, corrupt, or holding objects weights_only refuses
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torchrl_vaenav checkpoint: {err}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a torchrl_vaenav checkpoint (no '{FORMAT}' tag)")
    stored = data.get(DIGEST_KEY)
    if stored is None and data.get("version") != 1:
        raise CheckpointError(
            f"checkpoint {path} (version {data.get('version')!r}) has no {DIGEST_KEY} digest: it is damaged; "
            "only version 1 checkpoints load without one"
        )
    if stored is not None:
        actual = payload_digest(data)
        if stored != actual:
            raise CheckpointError(
                f"checkpoint {path} is corrupt: its content does not match its sha256 digest "
                f"(stored {str(stored)[:12]}..., computed {actual[:12]}...); the file was damaged after it was written"
            )
    if data.get("kind") != kind:
        raise CheckpointError(f"checkpoint {path} holds a {data.get('kind')!r}, expected a {kind!r}")
    return data


def save_vae(path: str | os.PathLike, vae) -> Path:
    """Save a :class:`~torchrl_vaenav.models.ConvVAE` (its widths and weights)."""
    return save_checkpoint(path, {"hparams": vae.hparams, "state_dict": vae.state_dict()}, kind="vae")


def load_vae(path: str | os.PathLike):
    """Rebuild a :class:`~torchrl_vaenav.models.ConvVAE` saved by :func:`save_vae`."""
    data = load_checkpoint(path, kind="vae")
    return vae_from_state(data, "hparams", "state_dict", source=path)


def vae_from_state(data: dict, hparams_key: str, weights_key: str, *, source) -> torch.nn.Module:
    """A :class:`~torchrl_vaenav.models.ConvVAE` from ``data[hparams_key]`` (its widths) and ``data[weights_key]``
    (a ``vae.pt``'s ``hparams`` / ``state_dict``, or a training checkpoint's ``vae_hparams`` / ``vae``).

    Raises:
        CheckpointError: the entries are missing or do not fit a ConvVAE (naming ``source``).
    """
    from torchrl_vaenav.models import ConvVAE

    try:
        vae = ConvVAE(**data[hparams_key])
        vae.load_state_dict(data[weights_key])
    except (KeyError, TypeError, RuntimeError, ValueError) as err:
        raise CheckpointError(f"checkpoint {source} does not match a ConvVAE: {err}") from None
    return vae
