"""Tell a durable, atomic write from an in-place one: which files and folders ``os.fsync`` flushed."""

import os
from pathlib import Path


def record_fsyncs(monkeypatch) -> set[tuple[int, int]]:
    """Patch ``os.fsync`` to record the ``(device, inode)`` of each file or folder it flushes; the set fills as
    the test goes."""
    flushed, real = set(), os.fsync

    def fsync(fd):
        st = os.fstat(fd)
        flushed.add((st.st_dev, st.st_ino))
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return flushed


def inode(path) -> tuple[int, int]:
    st = os.stat(path)
    return st.st_dev, st.st_ino


def durable(path, flushed) -> bool:
    """``path``'s file was flushed, and so was its folder (the rename that put the file there)."""
    return inode(path) in flushed and inode(Path(path).parent) in flushed
