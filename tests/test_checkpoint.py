import json
import os
import pickle
from pathlib import Path

import pytest
import torch
from durable import durable, inode, record_fsyncs

from torchrl_vaenav import checkpoint
from torchrl_vaenav.checkpoint import (
    CheckpointError,
    atomic_write,
    link_atomic,
    load_checkpoint,
    load_vae,
    payload_digest,
    save_checkpoint,
    save_vae,
    write_dir_atomic,
    write_json_atomic,
    write_text_atomic,
)
from torchrl_vaenav.models import ConvVAE


class Evil:
    """Unpickled, it writes the file MARKER in the current folder: what an unsafe loader would let it do."""

    def __reduce__(self):
        return (exec, (f"open({MARKER!r}, 'w').close()",))


MARKER = "UNPICKLED"


def test_vae_round_trip(tmp_path):
    torch.manual_seed(0)
    vae = ConvVAE(decoder_channels=(32, 16, 8))
    path = save_vae(tmp_path / "vae.pt", vae)
    loaded = load_vae(path)
    assert loaded.hparams == vae.hparams
    x = torch.rand(2, 3, 72, 178)
    assert torch.equal(loaded.encode(x), vae.encode(x))
    assert not list(tmp_path.glob("*.tmp")), "no temporary file is left behind"


def test_missing_corrupt_truncated_foreign_and_wrong_kind(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_vae(tmp_path / "nope.pt")
    good = save_vae(tmp_path / "vae.pt", ConvVAE())
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_vae(truncated)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_vae(garbage)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(CheckpointError, match="not a torchrl_vaenav checkpoint"):
        load_vae(foreign)
    other = save_checkpoint(tmp_path / "agent.pt", {"state_dict": {}}, kind="agent")
    with pytest.raises(CheckpointError, match="holds a 'agent', expected a 'vae'"):
        load_vae(other)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_a_pickled_payload_is_never_run(tmp_path, monkeypatch):
    """A checkpoint (torch's zip and a bare pickle) whose unpickling runs code: refused, and the code never ran."""
    monkeypatch.chdir(tmp_path)
    pickle.loads(pickle.dumps(Evil()))  # the payload is live: unpickled, it writes the marker
    assert (tmp_path / MARKER).exists()
    (tmp_path / MARKER).unlink()
    zipped, bare = tmp_path / "evil.pt", tmp_path / "evil_bare.pt"
    torch.save({"format": "torchrl_vaenav-checkpoint", "version": 1, "kind": "vae", "x": Evil()}, zipped)
    bare.write_bytes(pickle.dumps({"format": "torchrl_vaenav-checkpoint", "version": 1, "kind": "vae", "x": Evil()}))
    for path in (zipped, bare):
        with pytest.raises(CheckpointError) as refused:
            load_vae(path)
        assert not (tmp_path / MARKER).exists(), f"loading {path.name} ran its pickled code"
        assert "corrupt or not a torchrl_vaenav checkpoint" in str(refused.value)


def test_mismatched_weights(tmp_path):
    path = save_checkpoint(
        tmp_path / "vae.pt", {"hparams": ConvVAE().hparams, "state_dict": {"w": torch.zeros(1)}}, kind="vae"
    )
    with pytest.raises(CheckpointError, match="does not match a ConvVAE"):
        load_vae(path)
    assert load_checkpoint(path, kind="vae")["state_dict"]["w"].shape == (1,)


def test_a_flipped_byte_in_the_middle_is_caught(tmp_path):
    path = save_vae(tmp_path / "vae.pt", ConvVAE())
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0x01  # inside the weights: torch.load itself reads this without complaint
    path.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match=r"vae\.pt is corrupt: its content does not match its sha256 digest"):
        load_vae(path)


def test_digest_is_stored_and_checked(tmp_path):
    path = save_checkpoint(tmp_path / "c.pt", {"weights": torch.arange(4.0), "counters": {"frames": 3}}, kind="test")
    data = torch.load(path, weights_only=True)
    assert data["version"] == 2 and len(data["sha256"]) == 64 and data["sha256"] == payload_digest(data)
    data["counters"]["frames"] = 4  # a changed number, written back without a new digest
    torch.save(data, path)
    with pytest.raises(CheckpointError, match="does not match its sha256 digest"):
        load_checkpoint(path, kind="test")
    del data["sha256"]
    torch.save(data, path)
    with pytest.raises(CheckpointError, match=r"\(version 2\) has no sha256 digest: it is damaged"):
        load_checkpoint(path, kind="test")
    with pytest.raises(ValueError, match="reserved key 'sha256'"):
        save_checkpoint(tmp_path / "d.pt", {"sha256": "x"}, kind="test")


def test_version_1_checkpoints_without_a_digest_still_load(tmp_path):
    path = tmp_path / "old.pt"
    torch.save({"format": "torchrl_vaenav-checkpoint", "version": 1, "kind": "test", "w": torch.ones(2)}, path)
    assert torch.equal(load_checkpoint(path, kind="test")["w"], torch.ones(2))


def test_the_folder_is_fsynced_after_the_rename(tmp_path, monkeypatch):
    events = []
    real_replace = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (events.append(("replace", Path(b).name)), real_replace(a, b)))
    monkeypatch.setattr(checkpoint, "_fsync_dir", lambda folder: events.append(("fsync_dir", Path(folder))))
    save_checkpoint(tmp_path / "c.pt", {"w": torch.zeros(1)}, kind="test")
    write_text_atomic(tmp_path / "a.json", "{}")
    atomic_write(tmp_path / "b.bin", lambda tmp: Path(tmp).write_bytes(b"x"))
    assert events == [
        ("replace", "c.pt"),
        ("fsync_dir", tmp_path),
        ("replace", "a.json"),
        ("fsync_dir", tmp_path),
        ("replace", "b.bin"),
        ("fsync_dir", tmp_path),
    ]


def test_write_text_atomic(tmp_path):
    path = write_text_atomic(tmp_path / "sub" / "records.json", "first")
    assert path.read_text() == "first"
    write_text_atomic(path, "é\r\nsecond")
    assert path.read_bytes() == "é\r\nsecond".encode()  # written as given: no newline translation
    assert sorted(p.name for p in path.parent.iterdir()) == ["records.json"], "no temporary file is left behind"

    with pytest.raises(TypeError, match="write_text_atomic writes a str, got bytes"):
        write_text_atomic(path, b"bytes")
    assert path.read_bytes() == "é\r\nsecond".encode() and len(list(path.parent.iterdir())) == 1


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_written_files_get_the_mode_open_gives(tmp_path, umask):
    """Not mkstemp's 0o600: the mode of a plain open() (and a folder's of a plain mkdir), 0o666 / 0o777 less the
    umask, so that the user's group reads a run as it reads any file the user writes."""
    old = os.umask(umask)
    try:
        paths = [
            save_checkpoint(tmp_path / "c.pt", {"w": torch.zeros(1)}, kind="test"),
            write_text_atomic(tmp_path / "a.json", "{}"),
            atomic_write(tmp_path / "b.bin", lambda tmp: Path(tmp).write_bytes(b"x")),
            write_json_atomic(tmp_path / "d.json", {"a": 1}),
            write_dir_atomic(tmp_path / "dump", lambda tmp: (Path(tmp) / "x").write_bytes(b"x")),
        ]
        with open(tmp_path / "plain", "w"):
            pass
        os.mkdir(tmp_path / "plain_dir")
    finally:
        os.umask(old)
    assert (tmp_path / "plain").stat().st_mode & 0o777 == 0o666 & ~umask
    assert (tmp_path / "plain_dir").stat().st_mode & 0o777 == 0o777 & ~umask
    for path in paths:
        plain = tmp_path / ("plain_dir" if path.is_dir() else "plain")
        assert oct(path.stat().st_mode & 0o777) == oct(plain.stat().st_mode & 0o777), path.name


def test_write_json_atomic_writes_only_valid_json(tmp_path):
    path = write_json_atomic(tmp_path / "s.json", {"best": None, "path": tmp_path}, default=str)
    assert json.loads(path.read_text()) == {"best": None, "path": str(tmp_path)}
    for bad in (float("-inf"), float("nan")):
        with pytest.raises(ValueError, match=r"s\.json not written: its data holds a NaN or an infinity"):
            write_json_atomic(path, {"counters": {"best_eval": bad}})
    assert json.loads(path.read_text())["best"] is None, "the file written before is left as it was"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json"]


@pytest.mark.parametrize("hard_links", [True, False])
def test_link_atomic_is_durable_with_or_without_hard_links(tmp_path, monkeypatch, hard_links):
    latest, previous = tmp_path / "latest.pt", tmp_path / "previous.pt"
    latest.write_bytes(b"new")
    previous.write_bytes(b"old")
    if not hard_links:

        def no_links(src, dst):
            raise OSError("hard links are not supported here")

        monkeypatch.setattr(os, "link", no_links)
    flushed = record_fsyncs(monkeypatch)
    link_atomic(latest, previous)
    assert previous.read_bytes() == b"new" and inode(tmp_path) in flushed, "the rename is flushed"
    # a hard link is the file latest.pt is (flushed when it was written); a copy is a new file, flushed too
    assert inode(previous) == inode(latest) if hard_links else durable(previous, flushed)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest.pt", "previous.pt"]
