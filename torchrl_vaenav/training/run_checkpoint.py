"""A training run's checkpoints: what a ``latest.pt`` holds (:func:`trainer_state`), how an older one is brought
up to date (:func:`migrate`) and loaded back (:func:`load_trainer_state`), and the run folder's files
(:class:`RunCheckpoints`: ``latest.pt`` with the replay buffer's dump beside it, ``previous.pt``, ``best.pt``).

A checkpoint's payload carries :data:`STATE_VERSION` under ``"state_version"``; one written before it existed
(version 0) lacks what later versions added (the obstacles each training flight passed, the seconds per part of
the loop, the generators of the mirror and VAE lanes), which :func:`migrate` fills in as a fresh run of the same
seed has them. The file format around the payload (digest, kind) is :mod:`torchrl_vaenav.checkpoint`'s.
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import torch

from torchrl_vaenav.agent_io import CHECKPOINT_KIND
from torchrl_vaenav.checkpoint import CheckpointError, link_atomic, load_checkpoint, save_checkpoint
from torchrl_vaenav.config import resume_changes, selection_score
from torchrl_vaenav.training import buffer as rb
from torchrl_vaenav.training.bookkeeping import History, counters_from, load_fields, timing_from
from torchrl_vaenav.training.buffer import DUMP_PREFIX
from torchrl_vaenav.training.lanes import lane_generator
from torchrl_vaenav.training.schedules import start_after

__all__ = [
    "STATE_VERSION",
    "RunCheckpoints",
    "check_finite",
    "keep_previous",
    "load_trainer_state",
    "migrate",
    "prepare_output_dir",
    "resume",
    "trainer_state",
]

STATE_VERSION = 1  # of a training checkpoint's payload (what migrate() brings an older one up to)


def trainer_state(trainer) -> dict:
    """A :class:`~torchrl_vaenav.training.td3.Trainer`'s state: weights, optimisers, counters, history, generators."""
    payload = {
        "state_version": STATE_VERSION,
        "model": trainer.cfg.model.name,
        "config": trainer.cfg.to_dict(),
        "loss": trainer.loss.state_dict(),
        "actor": trainer.actor.state_dict(),
        "actor_opt": trainer.optimizers["actor"].state_dict(),
        "critic_opt": trainer.optimizers["critic"].state_dict(),
        "counters": dict(vars(trainer.counters)),
        "timing": dict(vars(trainer.timing)),
        "history": trainer.history.record(),
        "rng": {
            "torch": torch.get_rng_state(),
            "env": trainer.env.base_env.rng_state(),
            "mirror": trainer.mirror_rng.get_state(),
        },
    }
    if trainer.vae is not None:
        payload["rng"]["vae"] = trainer.vae_rng.get_state()
        payload["vae"] = trainer.vae.state_dict()
        payload["vae_hparams"] = trainer.vae.hparams
        payload["vae_opt"] = trainer.optimizers["vae"].state_dict()
    return payload


def migrate(data: dict, *, seed: int) -> dict:
    """``data`` (a training checkpoint's payload) at :data:`STATE_VERSION`, for a run seeded ``seed``; ``data``
    itself is left as it is.

    Version 0 (no ``state_version``) lacks ``history.flight_passed`` (none recorded), ``timing`` (the rates then
    count from the resume), ``rng.mirror`` and ``rng.vae`` (the lanes' generators, which the run had not drawn
    from: their seeded state).

    Raises:
        CheckpointError: written at a later version than this code reads.
    """
    version = data.get("state_version", 0)
    if not isinstance(version, int) or not 0 <= version <= STATE_VERSION:
        raise CheckpointError(
            f"a training checkpoint of state version {version!r}: this torchrl_vaenav reads versions 0 to "
            f"{STATE_VERSION} (was it written by a newer one?)"
        )
    if version == STATE_VERSION:
        return data
    rng = {"mirror": lane_generator(seed, "mirror").get_state(), **data["rng"]}
    if "vae" in data:
        rng.setdefault("vae", lane_generator(seed, "vae").get_state())
    history = {"flight_passed": [], **data["history"]}
    return {"timing": {}, **data, "history": history, "rng": rng, "state_version": STATE_VERSION}


def load_trainer_state(trainer, data: dict) -> None:
    """Continue ``trainer`` from a :func:`trainer_state` (a ``latest.pt`` of its configuration's model, of any
    version :func:`migrate` reads); counters, timing and history are loaded into the trainer's own objects."""
    path = trainer.out / "latest.pt"
    if data.get("model") != trainer.cfg.model.name:
        raise CheckpointError(f"{path} holds a {data.get('model')!r} agent, not {trainer.cfg.model.name!r}")
    changed = resume_changes(data["config"], trainer.cfg) if isinstance(data.get("config"), dict) else []
    if changed:
        raise CheckpointError(
            f"{path} was trained with another configuration ({'; '.join(changed)}): resume=true continues a run as "
            "it was configured; only collector.total_frames, the eval and plan sections, replay_buffer.checkpoint "
            "and keep_last_dump, vae.init and the keys that change no learning may differ. Pass the run's values, "
            "or choose another output_dir"
        )
    data = migrate(data, seed=trainer.cfg.seed)
    try:
        trainer.loss.load_state_dict(data["loss"])
        trainer.actor.load_state_dict(data["actor"])
        trainer.optimizers["actor"].load_state_dict(data["actor_opt"])
        trainer.optimizers["critic"].load_state_dict(data["critic_opt"])
        if trainer.vae is not None:
            trainer.vae.load_state_dict(data["vae"])
            trainer.optimizers["vae"].load_state_dict(data["vae_opt"])
    except (KeyError, RuntimeError, ValueError) as err:
        raise CheckpointError(f"{path} does not match this configuration: {err}") from None
    load_fields(trainer.counters, counters_from(data["counters"]))
    load_fields(trainer.timing, timing_from(data["timing"]))
    load_fields(trainer.history, History.from_record(data["history"]))
    torch.set_rng_state(data["rng"]["torch"])
    trainer.mirror_rng.set_state(data["rng"]["mirror"])
    if trainer.vae is not None:
        trainer.vae_rng.set_state(data["rng"]["vae"])
    trainer.env.base_env.set_rng_state(data["rng"]["env"])
    trainer.last_eval = trainer.history.eval[-1] if trainer.history.eval else None
    trainer.best_eval = best_of(trainer.history.eval, trainer.cfg.eval.select)


def best_of(evaluations: list[dict], rule: str) -> dict | None:
    """The periodic evaluation that chose best.pt: the first with the highest :func:`selection_score` (the trainer
    writes best.pt only on a higher score); ``None`` without one."""
    return max(evaluations, key=lambda s: selection_score(s, rule)) if evaluations else None


def resume(trainer) -> None:
    """Continue ``trainer`` from its run folder's ``latest.pt`` (or, where that fails its checks, ``previous.pt``),
    with the replay buffer of its dump (``replay_buffer.checkpoint``)."""
    cfg = trainer.cfg
    data = trainer.checkpoints.latest_or_previous()
    trainer.load_state_dict(data)
    frames = trainer.counters.frames
    trainer.annealing.step(frames, frames)  # the noise's scale is a function of the frames done
    if cfg.replay_buffer.checkpoint:
        trainer.buffer, trainer.buffer_restored = trainer.checkpoints.restore_buffer(
            trainer.buffer,
            data.get("replay_buffer"),
            frames=frames,
            finished=frames >= cfg.collector.total_frames,
            keys=rb.buffer_keys(trainer.spec, n_steps=cfg.optim.n_steps, mirror=trainer.mirror),
            start_after=start_after(cfg),
            capacity=cfg.replay_buffer.capacity,
        )


class RunCheckpoints:
    """The checkpoints in a run folder ``out`` and the replay buffer dump ``latest.pt`` names.

    A save of ``latest.pt`` keeps the one it replaces as ``previous.pt`` only when that one is good and at another
    frame count (:attr:`latest_frames`): not a broken one that the resume fell back from (it would replace the one
    good checkpoint), nor one of the same frames (the final save right after a scheduled one).
    """

    def __init__(self, out: Path) -> None:
        self.out = out
        self.latest_frames: int | None = None  # frames of the good latest.pt on disk (None: none, or a broken one)
        self.buffer_dump: str | None = None  # the buffer dump that latest.pt names
        self.buffer_version = 0  # counts writes into the buffer: an unchanged buffer is not dumped twice
        self._last_dump: tuple[tuple[int, int], dict] | None = None  # ((frames, buffer_version), its record)
        self.peak_disk_bytes: int | None = None  # the run folder's largest size at a save of this process

    def wrote(self) -> None:
        """Note a write into the buffer (a batch stored, its states refreshed)."""
        self.buffer_version += 1

    def latest_or_previous(self) -> dict:
        """``latest.pt``, or ``previous.pt`` (with a warning) when ``latest.pt`` fails its checks."""
        try:
            data = load_checkpoint(self.out / "latest.pt", kind=CHECKPOINT_KIND)
            self.latest_frames = int(data["counters"]["frames"])
            return data
        except CheckpointError as err:
            previous = self.out / "previous.pt"
            if not previous.is_file():
                raise
            data = load_checkpoint(previous, kind=CHECKPOINT_KIND)
            warnings.warn(f"{err}; resuming from {previous} instead", stacklevel=4)
            return data

    def restore_buffer(
        self, buffer, record, *, frames: int, finished: bool, keys: list, start_after: int, capacity: int
    ):
        """``(buffer, restored)``: ``buffer`` filled from the dump that the checkpoint's ``record`` names, or where
        there is none, or it does not match, a warning and an empty buffer (the run refills it, as before dumps
        existed). A ``finished`` run reads nothing."""
        if finished:  # nothing to train: the dump is kept or not at the end (finish)
            self.buffer_dump = record.get("dump") if isinstance(record, dict) else None
            return buffer, False
        refill = (
            f"the resumed run refills its replay buffer: TD3 and VAE updates wait until it holds "
            f"{start_after} new transitions"
        )
        if record is None:
            warnings.warn(
                f"the checkpoint at {frames} frames has no replay buffer dump (written with "
                f"replay_buffer.checkpoint=false, or before buffers were checkpointed); {refill}",
                stacklevel=4,
            )
            return buffer, False
        try:
            rb.load_buffer(buffer, self.out, record, frames=frames, keys=keys)
        except rb.BufferDumpError as err:
            named = self.out / str(record.get("dump") if isinstance(record, dict) else "")
            gone = not (named.exists() or named.is_symlink())
            hint = " (a finished run deletes its dump unless replay_buffer.keep_last_dump=true)" if gone else ""
            warnings.warn(f"{err}; {refill}{hint}", stacklevel=4)
            return rb.make_replay_buffer(capacity), False  # nothing half-loaded
        self.buffer_dump = record["dump"]
        self._last_dump = ((frames, self.buffer_version), record)
        return buffer, True

    def save(self, payload: dict, name: str, *, frames: int, buffer=None) -> Path:
        """Write ``payload`` as ``name`` atomically; ``latest.pt`` after a dump of ``buffer`` (``None``: none),
        which it names, the one it replaces kept as ``previous.pt``.

        The dump is complete and checked before the checkpoint that names it exists, and every other dump (the one
        before, an orphan a kill left) is deleted only once the new ``latest.pt`` is on disk. After a save one dump
        is left, the one ``latest.pt`` names; ``previous.pt`` keeps its weights and counters, and a resume from it
        refills the buffer. A kill at any moment leaves ``latest.pt`` with its dump.

        Raises:
            FloatingPointError: a weight is not finite (the run diverged): nothing is written, so the last
                good checkpoint stays intact.
        """
        check_finite(payload, frames)
        path = self.out / name
        if name != "latest.pt":
            return save_checkpoint(path, payload, kind=CHECKPOINT_KIND)
        record = None if buffer is None else self._dump(buffer, frames)
        payload["replay_buffer"] = record
        if path.is_file() and self.latest_frames not in (None, frames):
            keep_previous(path, self.out / "previous.pt")
        save_checkpoint(path, payload, kind=CHECKPOINT_KIND)
        self.latest_frames = frames
        self.buffer_dump = None if record is None else record["dump"]
        # the run folder's largest size: the new dump and the one before are both on disk now
        self.peak_disk_bytes = max(self.peak_disk_bytes or 0, rb.dump_bytes(self.out))
        rb.remove_dumps(self.out, keep={self.buffer_dump} - {None})
        return path

    def _dump(self, buffer, frames: int) -> dict:
        """Dump ``buffer`` beside ``latest.pt`` (:func:`~torchrl_vaenav.training.buffer_dump.dump_buffer`: written
        atomically, read back and checked), or reuse the last dump when nothing was written into the buffer since
        (the final save after a scheduled one) and it is still there."""
        key = (frames, self.buffer_version)
        if self._last_dump is not None and self._last_dump[0] == key:
            last = self.out / self._last_dump[1]["dump"]
            if last.is_dir() and not last.is_symlink():
                return self._last_dump[1]
        record = rb.dump_buffer(buffer, self.out, frames=frames)
        self._last_dump = (key, record)
        return record

    def finish(self, *, keep: bool) -> Path | None:
        """At the run's end: delete every dump but, where ``keep``, the one ``latest.pt`` names (returned)."""
        rb.remove_dumps(self.out, keep={self.buffer_dump} - {None} if keep else set())
        dump = self.out / self.buffer_dump if keep and self.buffer_dump else None
        return dump if dump is not None and dump.is_dir() else None


def prepare_output_dir(out: Path, *, resume: bool) -> Path:
    """Create the run folder ``out`` and delete what a killed write left in it (a checkpoint's temporary file, a
    buffer dump's temporary folder, or a link by either name, which is unlinked, never followed).

    Raises:
        FileExistsError: ``out`` holds a run and ``resume`` is false.
    """
    latest = out / "latest.pt"
    if not resume and latest.is_file():
        raise FileExistsError(
            f"{out} already holds a run ({latest}): pass resume=true to continue it, or choose another output_dir"
        )
    out.mkdir(parents=True, exist_ok=True)
    for stale in [*out.glob(".*.pt.*.tmp"), *out.glob(f".{DUMP_PREFIX}*.tmp")]:
        if stale.is_dir() and not stale.is_symlink():
            shutil.rmtree(stale)
        else:
            stale.unlink()
    return out


def check_finite(payload: dict, frames: int) -> None:
    """Refuse a checkpoint whose weights or optimizer state (an Adam moment, which a resumed run would step
    with) hold a NaN or an inf."""
    for part in ("actor", "loss", "vae"):
        for name, value in payload.get(part, {}).items():
            _refuse_non_finite(value, f"{part} weight {name!r}", frames)
    for part in ("actor_opt", "critic_opt", "vae_opt"):
        for index, state in payload.get(part, {}).get("state", {}).items():
            for name, value in state.items():
                _refuse_non_finite(value, f"{part} state {name!r} of parameter {index}", frames)


def _refuse_non_finite(value, what: str, frames: int) -> None:
    if torch.is_tensor(value) and value.is_floating_point() and not bool(torch.isfinite(value).all()):
        raise FloatingPointError(
            f"{what} is not finite at {frames} frames: the run diverged; the last good checkpoint is kept "
            "(check optim.* and vae.*)"
        )


def keep_previous(latest: Path, previous: Path) -> None:
    """Make ``previous`` the file ``latest`` is now (a hard link swapped in atomically, the folder fsynced; a
    durable copy where the file system has no hard links)."""
    link_atomic(latest, previous)
