"""Checkpoints written atomically and read without unpickling arbitrary objects.

A checkpoint is a ``torch.save`` of a dict holding only tensors, numbers, strings, lists and dicts;
it is written to a temporary file in the same folder, flushed to disk and renamed over the target, so a
crash leaves either the old file or the new one, never half of one. Loading uses
``torch.load(weights_only=True)``, which refuses any other object.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch

FORMAT = "torchrl_vaenav-checkpoint"
VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupt, truncated, foreign or of another model."""


def atomic_write(path: str | os.PathLike, write) -> Path:
    """Write a file atomically with a writer that takes a path: ``write(tmp)`` writes a temporary file
    beside ``path`` (same suffix, for writers that check it), which is fsynced and renamed over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def save_checkpoint(path: str | os.PathLike, payload: dict, *, kind: str) -> Path:
    """Write ``payload`` (tensors and plain data) to ``path`` atomically, tagged with ``kind``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save({"format": FORMAT, "version": VERSION, "kind": kind, **payload}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_checkpoint(path: str | os.PathLike, *, kind: str) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint` for ``kind``.

    Raises:
        CheckpointError: the file is missing, unreadable, not one of ours, or of another kind.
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
    if data.get("kind") != kind:
        raise CheckpointError(f"checkpoint {path} holds a {data.get('kind')!r}, expected a {kind!r}")
    return data


def save_vae(path: str | os.PathLike, vae) -> Path:
    """Save a :class:`~torchrl_vaenav.models.ConvVAE` (its widths and weights)."""
    return save_checkpoint(path, {"hparams": vae.hparams, "state_dict": vae.state_dict()}, kind="vae")


def load_vae(path: str | os.PathLike):
    """Rebuild a :class:`~torchrl_vaenav.models.ConvVAE` saved by :func:`save_vae`."""
    from torchrl_vaenav.models import ConvVAE

    data = load_checkpoint(path, kind="vae")
    try:
        vae = ConvVAE(**data["hparams"])
        vae.load_state_dict(data["state_dict"])
    except (KeyError, TypeError, RuntimeError, ValueError) as err:
        raise CheckpointError(f"checkpoint {path} does not match a ConvVAE: {err}") from None
    return vae
