"""The replay buffer checkpointed beside latest.pt: dumped atomically, restored on resume, refused (with a
warning and a refill) when missing, damaged or not the one latest.pt names."""

import contextlib
import dataclasses
import hashlib
import multiprocessing
import os
import re
import signal
import threading
import warnings
from pathlib import Path

import pytest
import torch
from smoke import smoke
from tensordict import NonTensorData, TensorDict

from torchrl_vaenav.agent_io import CHECKPOINT_KIND
from torchrl_vaenav.checkpoint import load_checkpoint
from torchrl_vaenav.config import validate
from torchrl_vaenav.training import Trainer, buffer_dump
from torchrl_vaenav.training import buffer as rb
from torchrl_vaenav.training.buffer import BufferDumpError, dump_buffer, load_buffer, remove_dumps, stored

KEYS = ["pixels", "worker", ("next", "done")]


def _batch(n: int, start: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(start)
    return TensorDict(
        {
            "pixels": torch.randint(0, 255, (n, 3, 8, 8), dtype=torch.uint8, generator=g),
            "worker": torch.arange(start, start + n).unsqueeze(-1),
            "next": {"done": torch.rand(n, 1, generator=g) > 0.9},
        },
        [n],
    )


def _filled(capacity: int, *batches: int):
    buffer = rb.make_replay_buffer(capacity)
    start = 0
    for n in batches:
        buffer.extend(_batch(n, start))
        start += n
    return buffer


@pytest.mark.parametrize("batches", [(30, 20), (40, 40, 15)], ids=["part-filled", "full-and-wrapped"])
def test_a_dump_restores_the_same_buffer(tmp_path, batches):
    buffer = _filled(64, *batches)
    record = dump_buffer(buffer, tmp_path, frames=sum(batches))
    restored = rb.make_replay_buffer(64)
    load_buffer(restored, tmp_path, record, frames=sum(batches), keys=KEYS)
    assert len(restored) == len(buffer) and restored.write_count == buffer.write_count
    assert (stored(restored) == stored(buffer)).all()
    # the next write lands where it would have landed in the buffer that was dumped
    buffer.extend(_batch(5, 999))
    restored.extend(_batch(5, 999))
    assert (stored(restored) == stored(buffer)).all()


def _dump_killed_midway(buffer, folder) -> None:
    """In a child process: dump ``buffer`` and SIGKILL the process once the storage is written, before the writer."""

    def killed(path):
        os.kill(os.getpid(), signal.SIGKILL)

    buffer.writer.dumps = killed
    dump_buffer(buffer, folder, frames=40)


def test_a_dump_is_written_atomically(tmp_path):
    buffer = _filled(64, 30)
    first = dump_buffer(buffer, tmp_path, frames=30)
    buffer.extend(_batch(10, 30))
    child = multiprocessing.get_context("fork").Process(target=_dump_killed_midway, args=(buffer, tmp_path))
    child.start()
    child.join(60)
    assert child.exitcode == -signal.SIGKILL
    # the kill left a temporary folder, with the storage in it, and no half-written dump under a final name
    left = sorted(p.name for p in tmp_path.iterdir())
    assert len(left) == 2 and left[1] == first["dump"] and left[0].startswith(f".{rb.DUMP_PREFIX}40-")
    assert left[0].endswith(".tmp") and (tmp_path / left[0] / "storage" / "pixels.memmap").is_file()
    # the previous dump is intact and loads; the temporary folder is never taken for a dump, and is removed
    load_buffer(rb.make_replay_buffer(64), tmp_path, first, frames=30, keys=KEYS)
    assert remove_dumps(tmp_path, keep={first["dump"]}) == [left[0]]
    assert sorted(p.name for p in tmp_path.iterdir()) == [first["dump"]]


def _flip_a_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        (lambda d: _flip_a_byte(d / "storage" / "pixels.memmap"), "is damaged: \\['storage/pixels.memmap'\\]"),
        (lambda d: (d / "storage" / "next" / "done.memmap").unlink(), "incomplete or altered: missing"),
        (lambda d: (d / "storage" / "pickle.pkl").write_bytes(b"x"), "incomplete or altered: .* extra"),
        (lambda d: os.rename(d, d.with_name(d.name + "-moved")), "does not exist"),
    ],
    ids=["flipped-byte", "missing-file", "extra-file", "missing-dump"],
)
def test_a_damaged_or_altered_dump_is_refused(tmp_path, damage, match):
    buffer = _filled(64, 30)
    record = dump_buffer(buffer, tmp_path, frames=30)
    damage(tmp_path / record["dump"])
    fresh = rb.make_replay_buffer(64)
    with pytest.raises(BufferDumpError, match=match):
        load_buffer(fresh, tmp_path, record, frames=30, keys=KEYS)
    assert len(fresh) == 0


def test_a_dump_of_another_checkpoint_or_buffer_is_refused(tmp_path):
    buffer = _filled(64, 40, 40)
    record = dump_buffer(buffer, tmp_path, frames=80)
    with pytest.raises(BufferDumpError, match="written at 80 frames, the checkpoint at 100"):
        load_buffer(rb.make_replay_buffer(64), tmp_path, record, frames=100, keys=KEYS)
    with pytest.raises(BufferDumpError, match="capacity 64 \\(full\\); this buffer's capacity is 128"):
        load_buffer(rb.make_replay_buffer(128), tmp_path, record, frames=80, keys=KEYS)
    with pytest.raises(BufferDumpError, match="holds .* this run stores"):
        load_buffer(rb.make_replay_buffer(64), tmp_path, record, frames=80, keys=["pixels"])
    with pytest.raises(BufferDumpError, match="record is malformed"):
        load_buffer(rb.make_replay_buffer(64), tmp_path, {"dump": record["dump"]}, frames=80, keys=KEYS)
    with pytest.raises(BufferDumpError, match="names no replay buffer dump of ours"):
        load_buffer(rb.make_replay_buffer(64), tmp_path, {**record, "dump": "../elsewhere"}, frames=80, keys=KEYS)


class _Payload:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (Path(self.marker), "ran"))


def test_a_dump_holding_a_pickle_is_never_unpickled(tmp_path):
    """Even a crafted dump whose record matches it (a forged latest.pt) loads without unpickling."""
    marker = tmp_path / "marker"
    buffer = _filled(64, 10)
    record = dump_buffer(buffer, tmp_path / "run", frames=10)
    crafted = TensorDict({**stored(buffer).to_dict(), "evil": NonTensorData(_Payload(str(marker)), batch_size=[10])})
    dump = tmp_path / "run" / record["dump"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        crafted.memmap(dump / "storage", existsok=True)
    assert any("pickle" in p.name for p in (dump / "storage").rglob("*")), "the crafted dump holds a pickle"
    record = {**record, "files": buffer_dump._digests(dump)}
    with pytest.raises(BufferDumpError, match="cannot be read|holds"):
        load_buffer(rb.make_replay_buffer(64), tmp_path / "run", record, frames=10, keys=[*KEYS, "evil"])
    assert not marker.exists(), "the pickle's payload ran"


# ------------------------------------------------------------------------------------------- the trainer
def _cfg(tmp_path, **changes):
    # updates start after 200 frames: a resume at 200 that refilled its buffer would wait another 200. These runs
    # are extended once finished: they keep their last dump (replay_buffer.keep_last_dump)
    changes = {"eval.final_flights": 0, "eval.every_frames": 10_000, "replay_buffer.keep_last_dump": True, **changes}
    cfg = smoke(tmp_path, "stm", **changes)
    cfg.collector.init_random_frames, cfg.collector.total_frames = 200, 200
    return cfg


def _resumed(cfg, total_frames: int):
    resumed = dataclasses.replace(cfg, resume=True)
    resumed.collector = dataclasses.replace(cfg.collector, total_frames=total_frames)
    return resumed


def _dumps(out) -> list[str]:
    return sorted(p.name for p in Path(out).iterdir() if rb.DUMP_PREFIX in p.name)


def test_resume_restores_the_buffer_and_updates_at_once(tmp_path):
    cfg = _cfg(tmp_path / "killed")
    trainer = Trainer(cfg)
    trainer.run()
    trainer.close()
    before = stored(trainer.buffer).clone()
    counters = trainer.counters
    assert counters.frames == 200 and counters.td3_updates == 20 and counters.vae_updates == 2 + 10

    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # a restored buffer warns of nothing
        resumed = Trainer(_resumed(cfg, 300))
    assert resumed.buffer_restored
    assert len(resumed.buffer) == len(before) == 200 and resumed.buffer.write_count == 200
    assert (stored(resumed.buffer) == before).all(), "the same transitions, in the same slots"
    result = resumed.run()
    resumed.close()
    # the first batch after the resume earns its updates (100 frames: 20 TD3 and 10 VAE), as in a run never killed
    assert result.counters.td3_updates == 40 and result.counters.vae_updates == 22

    reference = Trainer(_resumed(_cfg(tmp_path / "uninterrupted"), 300))  # resume=true on an empty folder
    reference.run()
    reference.close()
    assert (reference.counters.td3_updates, reference.counters.vae_updates) == (40, 22)
    assert len(reference.buffer) == len(resumed.buffer) == 300


def test_a_resume_before_the_random_frames_are_done_finishes_them(tmp_path, monkeypatch):
    cfg = _cfg(tmp_path)
    cfg.collector.total_frames = 100
    trainer = Trainer(cfg)
    trainer.run()
    trainer.close()
    resumed = Trainer(_resumed(cfg, 300))
    asked = []
    make_collection = resumed.make_collection
    monkeypatch.setattr(resumed, "make_collection", lambda *a: (asked.append(a), make_collection(*a))[1])
    result = resumed.run()
    resumed.close()
    assert resumed.buffer_restored and asked == [(200, 100)], "200 frames to go, the last 100 random ones first"
    assert (result.counters.td3_updates, result.counters.vae_updates) == (40, 22), "as uninterrupted (see above)"


def test_one_dump_follows_latest(tmp_path, monkeypatch):
    trainer = Trainer(_cfg(tmp_path))
    out = trainer.out

    def named(name):
        return load_checkpoint(out / name, kind=CHECKPOINT_KIND)["replay_buffer"]["dump"]

    try:
        seen = []
        for frames in (100, 200, 300):
            trainer.buffer.extend(_batch(10, frames))
            trainer.counters.frames = frames
            trainer.save()
            seen.append(named("latest.pt"))
            assert _dumps(out) == [seen[-1]], "after a save, the dump latest.pt names and no other"
            if len(seen) > 1:
                assert named("previous.pt") == seen[-2], "previous.pt keeps its record (its dump is gone)"
        # a save with nothing new in the buffer (the final save after a scheduled one) reuses its dump, and
        # previous.pt stays the checkpoint before (not a copy of latest.pt at the same frames)
        previous = (out / "previous.pt").read_bytes()
        trainer.save()
        assert named("latest.pt") == seen[-1] and named("previous.pt") == seen[-2]
        assert (out / "previous.pt").read_bytes() == previous and _dumps(out) == [seen[-1]]
        assert trainer.checkpoints.peak_disk_bytes > rb.dump_bytes(out), "the dump before was still there at the peak"

        # a dump that does not read back as the buffer is refused before latest.pt names it: latest.pt and
        # its dump stay as they were, and the new folder is deleted
        latest = (out / "latest.pt").read_bytes()
        trainer.buffer.extend(_batch(10, 400))
        trainer.counters.frames = 400
        monkeypatch.setattr(buffer_dump, "_listing", lambda path: [])
        with pytest.raises(BufferDumpError, match="reads back as"):
            trainer.save()
        assert (out / "latest.pt").read_bytes() == latest and _dumps(out) == [seen[-1]]
    finally:
        trainer.close()


def test_a_finished_run_keeps_no_dump_unless_asked(tmp_path):
    with pytest.raises(ValueError, match="replay_buffer.keep_last_dump must be true or false, got 1"):
        validate(_cfg(tmp_path, **{"replay_buffer.keep_last_dump": 1}))
    cfg = _cfg(tmp_path / "default", **{"replay_buffer.keep_last_dump": False})
    trainer = Trainer(cfg)
    result = trainer.run()
    trainer.close()
    out = Path(cfg.output_dir)
    assert _dumps(out) == [] and result.buffer_dump is None
    assert result.peak_disk_bytes > rb.dump_bytes(out), "the peak held the dumps the finished run deleted"
    assert "no replay buffer dump kept (replay_buffer.keep_last_dump=true" in result.disk_line()
    # extending it: a warning that says why, then a refill
    with pytest.warns(UserWarning, match="does not exist.*refills.*unless replay_buffer.keep_last_dump=true"):
        Trainer(_resumed(cfg, 300)).close()

    kept = _cfg(tmp_path / "kept")
    trainer = Trainer(kept)
    result = trainer.run()
    trainer.close()
    named = load_checkpoint(Path(kept.output_dir) / "latest.pt", kind=CHECKPOINT_KIND)["replay_buffer"]["dump"]
    assert _dumps(kept.output_dir) == [named] and result.buffer_dump == Path(kept.output_dir) / named
    line = result.disk_line()
    assert f"replay buffer dump kept to extend the run: {result.buffer_dump} (" in line and " at the peak, " in line
    # a finished run started again (to fly its evaluation again) reads no buffer and keeps its dump
    again = Trainer(dataclasses.replace(kept, resume=True))
    assert not again.buffer_restored and len(again.buffer) == 0
    again.run()
    again.close()
    assert _dumps(kept.output_dir) == [named]


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        (lambda out, name: __import__("shutil").rmtree(out / name), "does not exist"),
        (lambda out, name: _flip_a_byte(out / name / "storage" / "pixels.memmap"), "is damaged"),
    ],
    ids=["missing", "damaged"],
)
def test_a_missing_or_damaged_dump_warns_and_refills(tmp_path, damage, match):
    cfg = _cfg(tmp_path)
    trainer = Trainer(cfg)
    trainer.run()
    trainer.close()
    out = Path(cfg.output_dir)
    damage(out, load_checkpoint(out / "latest.pt", kind=CHECKPOINT_KIND)["replay_buffer"]["dump"])
    refill = "; the resumed run refills its replay buffer: TD3 and VAE updates wait until it holds 200 new"
    with pytest.warns(UserWarning, match=f"{match}.*{refill}"):
        resumed = Trainer(_resumed(cfg, 300))
    assert not resumed.buffer_restored and len(resumed.buffer) == 0
    result = resumed.run()
    resumed.close()
    # as before buffers were checkpointed: the 100 new frames are fewer than the 200 the updates wait for
    assert result.counters.frames == 300 and result.counters.td3_updates == 20
    assert len(_dumps(out)) == 1, "a new dump replaces the unusable one"


def test_replay_buffer_checkpoint_false_writes_and_reads_none(tmp_path):
    with pytest.raises(ValueError, match="replay_buffer.checkpoint must be true or false, got 'yes'"):
        validate(_cfg(tmp_path, **{"replay_buffer.checkpoint": "yes"}))
    cfg = _cfg(tmp_path, **{"replay_buffer.checkpoint": False})
    trainer = Trainer(cfg)
    trainer.run()
    trainer.close()
    out = Path(cfg.output_dir)
    assert _dumps(out) == [] and load_checkpoint(out / "latest.pt", kind=CHECKPOINT_KIND)["replay_buffer"] is None
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # refilling is what was asked for: no warning
        resumed = Trainer(_resumed(cfg, 300))
    resumed.close()
    assert not resumed.buffer_restored and len(resumed.buffer) == 0
    # a checkpoint without a dump, resumed with replay_buffer.checkpoint=true: a warning, then a refill
    again = _resumed(cfg, 300)
    again.replay_buffer = dataclasses.replace(cfg.replay_buffer, checkpoint=True)
    with pytest.warns(UserWarning, match="has no replay buffer dump"):
        Trainer(again).close()


# ------------------------------------------------------------------------------------------- what a dump may hold
def _load_in_a_thread(folder, record, frames) -> tuple:
    """``load_buffer`` in a thread: (whether it returned within 20 s, what it raised)."""
    raised = []

    def load():
        try:
            load_buffer(rb.make_replay_buffer(64), folder, record, frames=frames, keys=KEYS)
        except BaseException as err:  # handed to the test
            raised.append(err)

    thread = threading.Thread(target=load, daemon=True)
    thread.start()
    thread.join(20)
    return not thread.is_alive(), raised


def test_a_fifo_in_a_dump_is_refused_without_blocking(tmp_path):
    buffer = _filled(64, 30)
    record = dump_buffer(buffer, tmp_path, frames=30)
    fifo = tmp_path / record["dump"] / "storage" / "pixels.memmap"
    fifo.unlink()
    os.mkfifo(fifo)
    try:
        returned, raised = _load_in_a_thread(tmp_path, record, 30)
    finally:  # a reader blocked in open() returns once a writer opens the FIFO
        with contextlib.suppress(OSError):
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
    assert returned, "load_buffer blocked on a FIFO inside the dump"
    assert len(raised) == 1 and isinstance(raised[0], BufferDumpError)
    assert re.search(r"holds .*pixels.memmap.* not a plain file", str(raised[0])), raised[0]


def test_a_dump_folder_that_is_a_link_is_refused(tmp_path):
    buffer = _filled(64, 30)
    record = dump_buffer(buffer, tmp_path / "run", frames=30)
    dump = tmp_path / "run" / record["dump"]
    os.rename(dump, tmp_path / "elsewhere")
    dump.symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    fresh = rb.make_replay_buffer(64)
    with pytest.raises(BufferDumpError, match="is a link, not a folder"):
        load_buffer(fresh, tmp_path / "run", record, frames=30, keys=KEYS)
    assert len(fresh) == 0


class _RacingHashlib:
    """``hashlib`` for :mod:`~torchrl_vaenav.training.buffer_dump`, but once a digest of each of the dump's ``files``
    files has been taken, ``change()`` runs: a writer that alters the dump right after it was checked."""

    def __init__(self, files: int, change) -> None:
        self.left, self.change = files, change

    def _taken(self) -> None:
        self.left -= 1
        if self.left == 0:
            self.change()

    def _wrap(self, digest):
        hexdigest = digest.hexdigest
        racing = self

        class Digest:
            def update(self, data):
                digest.update(data)

            def hexdigest(self):
                out = hexdigest()
                racing._taken()
                return out

        return Digest()

    def sha256(self, *data):
        return self._wrap(hashlib.sha256(*data))

    def file_digest(self, f, name):
        return self._wrap(hashlib.file_digest(f, name))


def test_the_transitions_restored_are_the_bytes_checked(tmp_path, monkeypatch):
    buffer = _filled(64, 30)
    record = dump_buffer(buffer, tmp_path, frames=30)
    pixels = tmp_path / record["dump"] / "storage" / "pixels.memmap"
    monkeypatch.setattr(buffer_dump, "hashlib", _RacingHashlib(len(record["files"]), lambda: _flip_a_byte(pixels)))
    restored = rb.make_replay_buffer(64)
    try:
        load_buffer(restored, tmp_path, record, frames=30, keys=KEYS)
    except BufferDumpError:
        return  # refused: as good as reading what was checked
    assert (stored(restored) == stored(buffer)).all(), "the buffer holds bytes that were changed after the check"


def test_removing_a_linked_dump_removes_the_link_only(tmp_path):
    target = tmp_path / "elsewhere"
    target.mkdir()
    (target / "keep.txt").write_text("not the run's")
    (tmp_path / "run").mkdir()
    link = tmp_path / "run" / f"{rb.DUMP_PREFIX}100-deadbeef"
    link.symlink_to(target, target_is_directory=True)
    assert remove_dumps(tmp_path / "run", keep=set()) == [link.name]
    assert not os.path.lexists(link) and (target / "keep.txt").read_text() == "not the run's"


def test_a_linked_dump_in_the_run_folder_does_not_crash_save(tmp_path):
    target = tmp_path / "elsewhere"
    target.mkdir()
    (target / "keep.txt").write_text("not the run's")
    trainer = Trainer(_cfg(tmp_path / "run"))
    try:
        link = trainer.out / f"{rb.DUMP_PREFIX}50-deadbeef"
        link.symlink_to(target, target_is_directory=True)
        trainer.buffer.extend(_batch(10))
        trainer.counters.frames = 100
        trainer.save()
        assert not os.path.lexists(link) and (target / "keep.txt").is_file()
        assert len(_dumps(trainer.out)) == 1
    finally:
        trainer.close()
