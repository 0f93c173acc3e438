"""One training function for the four models: TorchRL collector, replay buffer, TD3Loss, and the VAE
trained beside it from the same buffer.

Read as TorchRL's ``sota-implementations/td3``: ``make_*`` factories build every part from a
:class:`~torchrl_vaenav.config.TrainConfig`, then :meth:`Trainer.run` is the loop. Per collector batch:
store it (pixels and depth once per transition, depth as float16) -> once the buffer holds the random
initial frames, ``vae.update_every`` frames earn one VAE update and each frame ``utd_ratio`` TD3 updates
(critic every update, actor and target networks every second), each from its own buffer sample and with
its own optimiser -> the collector's workers receive the new weights -> evaluation, checkpoint and
buffer-refresh schedules. The env's ``VAEEncode`` holds the encoder being trained.

Each ``latest.pt`` is written with a dump of the replay buffer beside it (``replay_buffer.checkpoint``), so a
resumed run continues with the buffer it had, its updates going on from the first batch; without a
matching dump it warns and refills the buffer first.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import json
import math
import shutil
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torchrl.checkpoint import StopOnSignal
from torchrl.data import TensorDictReplayBuffer
from torchrl.objectives import SoftUpdate, TD3Loss
from tqdm.auto import tqdm

from torchrl_vaenav import hardware, keys
from torchrl_vaenav.agent_io import CHECKPOINT_KIND
from torchrl_vaenav.checkpoint import (
    CheckpointError,
    link_atomic,
    load_checkpoint,
    load_vae,
    save_checkpoint,
    write_json_atomic,
)
from torchrl_vaenav.config import TrainConfig, corridor_of, resolve_device, validate
from torchrl_vaenav.envs.factory import EPISODE_REWARD, make_base_env, make_env, make_state_transforms
from torchrl_vaenav.evaluation import fly_policy, summarise
from torchrl_vaenav.evaluation.figures import obstacle_counts, obstacle_progress
from torchrl_vaenav.evaluation.plan import CHECKPOINT_FILES, fly_plan
from torchrl_vaenav.models import ConvVAE, ModelSpec, make_agent, make_exploration, model_spec
from torchrl_vaenav.objectives import CompiledTD3Loss, VAELoss
from torchrl_vaenav.run_logs import RunLogger, counters_record
from torchrl_vaenav.training import buffer as rb
from torchrl_vaenav.training.buffer import DUMP_PREFIX, WORKER, loss_keys, refresh_states, sample_entries
from torchrl_vaenav.training.collection import WorkerCollection
from torchrl_vaenav.transforms.mirror import mirror_share

__all__ = [
    "CHECKPOINT_KIND",
    "TrainResult",
    "Trainer",
    "make_collector",
    "make_loss",
    "make_optimizers",
    "make_td3_agent",
    "make_vae",
    "train",
]

POLICY_DELAY = 2  # critic updates per actor (and target) update, as in TD3
# eval.layouts: the periodic evaluation's rates and distance are the mean over its corridors
PERIODIC_MEANS = ("success_rate", "average_distance_m", "average_avoidance_rate")
# torch threads of each lane while a batch's VAE updates run beside its TD3 updates (vae.concurrent): one core each
LANE_THREADS = 1
MAX_SKIPPED_IN_A_ROW = 50  # non-finite updates in a row (VAE or TD3) before training stops with an error


# ------------------------------------------------------------------------------------------- factories
def make_vae(cfg: TrainConfig, device: torch.device) -> ConvVAE | None:
    """The VAE trained beside TD3 (fresh, or ``vae.init``'s), or ``None`` for a model that reads pixels."""
    if not model_spec(cfg.model.name).uses_vae:
        return None
    return (ConvVAE() if cfg.vae.init is None else load_vae(cfg.vae.init)).to(device)


def make_td3_agent(cfg: TrainConfig, env, device: torch.device):
    """``(actor, qvalue, exploration policy)`` on ``device``, shapes materialised on one reset of ``env``."""
    actor, qvalue = make_agent(cfg.model.name, env.action_spec, frames=cfg.model.frames)
    with torch.no_grad():
        actor(env.reset())
    actor.to(device)
    qvalue.to(device)
    explore = make_exploration(
        actor,
        env.action_spec.to(device),
        kind=cfg.collector.exploration,
        scale=cfg.collector.exploration_scale,
        final_scale=cfg.collector.exploration_final_scale,
        anneal_frames=cfg.collector.total_frames,
    ).to(device)
    return actor, qvalue, explore


def make_loss(cfg: TrainConfig, actor, qvalue, action_spec, device: torch.device) -> tuple[TD3Loss, SoftUpdate]:
    """TorchRL's ``TD3Loss`` (twin critic, target policy smoothing), or with ``optim.compile`` its subclass
    :class:`~torchrl_vaenav.objectives.CompiledTD3Loss` (the same losses as compiled tensor functions), and its
    ``SoftUpdate``."""
    o = cfg.optim
    spec = model_spec(cfg.model.name)
    common = dict(action_spec=action_spec, num_qvalue_nets=2, policy_noise=o.policy_noise, noise_clip=o.noise_clip)
    if o.compile:
        loss = CompiledTD3Loss(actor, qvalue, loss_function="l2", compile=True, **common)
    else:
        loss = TD3Loss(actor, qvalue, loss_function="l2", deactivate_vmap=not spec.vmap_critics, **common)
    loss.make_value_estimator(gamma=o.gamma)
    loss.to(device)
    return loss, SoftUpdate(loss, tau=o.tau)


def make_optimizers(cfg: TrainConfig, loss: TD3Loss, vae: ConvVAE | None) -> dict[str, torch.optim.Optimizer]:
    """One Adam per part: ``actor``, ``critic`` and (for the VAE models) ``vae``; fused (one kernel over all the
    parameters, on the CPU as on CUDA): a sixth of the for-loop Adam's time per step for the stm critics."""
    o = cfg.optim
    optimizers = {
        "actor": torch.optim.Adam(loss.actor_network_params.values(True, True), lr=o.actor_lr, fused=True),
        "critic": torch.optim.Adam(loss.qvalue_network_params.values(True, True), lr=o.critic_lr, fused=True),
    }
    if vae is not None:
        optimizers["vae"] = torch.optim.Adam(vae.parameters(), lr=cfg.vae.lr, fused=True)
    return optimizers


def make_collector(
    cfg: TrainConfig,
    policy,
    *,
    env,
    vae: ConvVAE | None,
    device: torch.device,
    total_frames: int,
    init_random_frames: int = 0,
    frames_done: int = 0,
) -> WorkerCollection:
    """The collector over ``collector.num_workers`` envs (see :mod:`~torchrl_vaenav.training.collection`)."""
    cc = cfg.collector
    common = dict(
        frames_per_batch=cc.frames_per_batch, total_frames=total_frames, init_random_frames=init_random_frames
    )
    if cc.num_workers == 1 and cc.backend == "local" and cc.encode == "main":
        return WorkerCollection(policy, env=env, vae=vae, seeds=[cfg.seed], device=device, **common)
    # one seed per worker, fresh after a resume (the workers' generators are not checkpointed)
    seeds = np.random.SeedSequence([cfg.seed, frames_done]).generate_state(cc.num_workers)
    return WorkerCollection(
        policy,
        make_base_env=functools.partial(make_base_env, cfg, training=True),
        make_env=functools.partial(_make_env_for, cfg),
        transforms=functools.partial(make_state_transforms, cfg, vae, training=True),
        vae=vae,
        seeds=[int(s) for s in seeds],
        backend=cc.backend,
        encode=cc.encode,
        device=device,
        **common,
    )


def _make_env_for(cfg: TrainConfig, seed: int, vae: ConvVAE | None):
    return make_env(cfg, vae, seed=seed, training=True)


# ------------------------------------------------------------------------------------------- bookkeeping
@dataclass
class Counters:
    frames: int = 0
    td3_updates: int = 0
    vae_updates: int = 0
    flights: int = 0
    vae_warm: bool = False
    best_eval: float = -math.inf
    train_seconds: float = 0.0
    vae_skipped: int = 0  # VAE updates skipped because the loss or a gradient was not finite
    td3_skipped: int = 0  # TD3 updates skipped because a loss was not finite


@dataclass
class Timing:
    """Seconds spent in each part of the loop."""

    collect: float = 0.0
    td3: float = 0.0
    vae: float = 0.0
    refresh: float = 0.0
    eval: float = 0.0
    checkpoint: float = 0.0

    @contextlib.contextmanager
    def __call__(self, part: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            setattr(self, part, getattr(self, part) + time.perf_counter() - t0)


class Every:
    """A schedule in env frames: due once each time the frame count passes the next multiple of ``every``."""

    def __init__(self, every: int | None, frames_done: int) -> None:
        self.every = every
        self.next = None if every is None else (frames_done // every + 1) * every

    def due(self, frames: int) -> bool:
        if self.next is None or frames < self.next:
            return False
        while self.next <= frames:
            self.next += self.every
        return True


class PerFrame:
    """How many updates new frames earn at ``rate`` updates per frame (the fraction carries over)."""

    def __init__(self, rate: float) -> None:
        self.rate, self.credit = rate, 0.0

    def earned(self, frames: int) -> int:
        self.credit += frames * self.rate
        n = int(self.credit)
        self.credit -= n
        return n


@dataclass
class TrainResult:
    output_dir: Path
    counters: Counters
    timing: Timing
    last_eval: dict | None
    best_eval: dict | None
    history: dict = field(default_factory=dict)
    interrupted: bool = False
    test: dict[str, dict] | None = None  # the test flights' summaries per corridor (train() fills it)
    # the replay buffer dump left beside latest.pt (None: none kept), and the run folder's largest size (bytes,
    # measured at each checkpoint of this process while two dumps exist; None: no checkpoint was written)
    buffer_dump: Path | None = None
    peak_disk_bytes: int | None = None

    def disk_line(self) -> str:
        """The run's disk use for its end lines: at the peak, now, and the buffer dump kept (where, how large)."""
        now = rb.dump_bytes(self.output_dir)
        peak = "" if self.peak_disk_bytes is None else f"{_size(max(self.peak_disk_bytes, now))} at the peak, "
        if self.buffer_dump is None:
            kept = "no replay buffer dump kept (replay_buffer.keep_last_dump=true keeps one to extend the run)"
        else:
            why = "to resume" if self.interrupted else "to extend the run"
            kept = f"replay buffer dump kept {why}: {self.buffer_dump} ({_size(rb.dump_bytes(self.buffer_dump))})"
        return f"disk: {peak}{_size(now)} left in the run directory; {kept}"


def _size(n: int) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e9 else f"{n / 1e6:.0f} MB"


def _say_stopping(signal_name: str) -> None:
    print(
        f"\n{signal_name}: stopping at the next safe point to save a checkpoint (send it again to abort)",
        file=sys.stderr,
    )


# ------------------------------------------------------------------------------------------- trainer
class Trainer:
    """Builds everything from a :class:`~torchrl_vaenav.config.TrainConfig` with the ``make_*`` factories and
    runs the loop (:meth:`run`)."""

    def __init__(self, cfg: TrainConfig) -> None:
        self.cfg = cfg = validate(cfg)
        self.spec: ModelSpec = model_spec(cfg.model.name)
        self.out = _prepare_output_dir(Path(cfg.output_dir), resume=cfg.resume)
        torch.manual_seed(cfg.seed)  # the env's simulator has its own generator, seeded by make_env
        self.device = resolve_device(cfg.device)  # networks and updates; envs and the buffer stay on the CPU
        self.vae = make_vae(cfg, self.device)
        self.env = make_env(cfg, self.vae, seed=cfg.seed, training=True)
        self.actor, self.qvalue, self.explore = make_td3_agent(cfg, self.env, self.device)
        self.loss, self.target = make_loss(cfg, self.actor, self.qvalue, self.env.action_spec, self.device)
        self.optimizers = make_optimizers(cfg, self.loss, self.vae)
        self.vae_loss = None
        if self.vae is not None:
            # the VAE's random draws (its batches and posterior samples) come from a generator of its own, so a
            # run is the same whether its VAE updates run beside the TD3 updates (vae.concurrent) or after them
            self.vae_rng = torch.Generator().manual_seed(cfg.seed + 1)
            self.vae_loss = VAELoss(
                self.vae,
                beta=cfg.vae.beta,
                far=self.env.base_env.config.far,
                depth_range=cfg.vae.depth_range,
                generator=self.vae_rng,
            ).to(self.device)
        self.buffer: TensorDictReplayBuffer = rb.make_replay_buffer(cfg.replay_buffer.capacity)
        self.mirror = cfg.optim.mirror > 0  # the training env builds state_mirror, the buffer keeps it
        self.td3_keys = loss_keys(self.spec, n_steps=cfg.optim.n_steps, mirror=self.mirror)
        # which transitions of a TD3 batch are mirrored: a generator of its own, so that the TD3 noise draws are
        # those of a run without optim.mirror
        self.mirror_rng = torch.Generator().manual_seed(cfg.seed + 2)
        self.counters, self.timing = Counters(), Timing()
        self.history: dict[str, list] = {"flight_reward": [], "flight_distance": [], "flight_passed": [], "eval": []}
        self.last_eval = self.best_eval = None
        self._eval_envs: dict = {}  # layout (None: the configured one) -> its evaluation env, built when first flown
        self.last_records: list = []
        self._skipped_in_a_row = {"vae": 0, "td3": 0}
        self._vae_lane: concurrent.futures.ThreadPoolExecutor | None = None  # see vae.concurrent
        self.buffer_restored = False  # resumed with the buffer of its checkpoint (see _restore_buffer)
        self._clock_mark: float | None = None  # while the loop runs: up to when counters.train_seconds counts
        self._buffer_dump: str | None = None  # the buffer dump that latest.pt names
        self._buffer_version = 0  # counts writes into the buffer: an unchanged buffer is not dumped twice
        self._last_dump: tuple[tuple[int, int], dict] | None = None
        # frames of the good latest.pt on disk (None: none, or a broken one that the resume fell back from). A save
        # keeps the latest.pt it replaces as previous.pt only when it is good and at another frame count: not a
        # broken one (it would replace the one good checkpoint), nor one of the same frames (the final save
        # right after a scheduled one)
        self._latest_frames: int | None = None
        self._previous_dump: str | None = None  # the buffer dump that previous.pt names, where this process knows it
        # resume=true continues latest.pt; without one (killed before its first checkpoint) the run starts
        # from scratch and drops the partial logs of the attempt before
        resume_step = None
        if cfg.resume:
            if (self.out / "latest.pt").is_file():
                data = self._latest_or_previous()
                self.load_state_dict(data)
                self._anneal(self.counters.frames)  # the noise's scale is a function of the frames done
                self._restore_buffer(data.get("replay_buffer"))
                if self._latest_frames is None:  # resumed from previous.pt: it names the restored dump
                    self._previous_dump = self._buffer_dump
            resume_step = self.counters.frames
        self.logger = RunLogger(self.out, cfg, resume_step=resume_step)

    # ------------------------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        payload = {
            "model": self.cfg.model.name,
            "config": self.cfg.to_dict(),
            "loss": self.loss.state_dict(),
            "actor": self.actor.state_dict(),
            "actor_opt": self.optimizers["actor"].state_dict(),
            "critic_opt": self.optimizers["critic"].state_dict(),
            "counters": dict(vars(self.counters)),
            "timing": dict(vars(self.timing)),
            "history": {
                "flight_reward": list(self.history["flight_reward"]),
                "flight_distance": list(self.history["flight_distance"]),
                "flight_passed": list(self.history["flight_passed"]),
                "eval": [json.dumps(e) for e in self.history["eval"]],
            },
            "rng": {
                "torch": torch.get_rng_state(),
                "env": self.env.base_env.rng_state(),
                "mirror": self.mirror_rng.get_state(),
            },
        }
        if self.vae is not None:
            payload["rng"]["vae"] = self.vae_rng.get_state()
            payload["vae"] = self.vae.state_dict()
            payload["vae_hparams"] = self.vae.hparams
            payload["vae_opt"] = self.optimizers["vae"].state_dict()
        return payload

    def load_state_dict(self, data: dict) -> None:
        """Continue from a :meth:`state_dict` (a ``latest.pt`` of this configuration's model)."""
        path = self.out / "latest.pt"
        if data.get("model") != self.cfg.model.name:
            raise CheckpointError(f"{path} holds a {data.get('model')!r} agent, not {self.cfg.model.name!r}")
        try:
            self.loss.load_state_dict(data["loss"])
            self.actor.load_state_dict(data["actor"])
            self.optimizers["actor"].load_state_dict(data["actor_opt"])
            self.optimizers["critic"].load_state_dict(data["critic_opt"])
            if self.vae is not None:
                self.vae.load_state_dict(data["vae"])
                self.optimizers["vae"].load_state_dict(data["vae_opt"])
        except (KeyError, RuntimeError, ValueError) as err:
            raise CheckpointError(f"{path} does not match this configuration: {err}") from None
        known = set(Counters.__dataclass_fields__)
        self.counters = Counters(**{k: v for k, v in data["counters"].items() if k in known})
        # the seconds per part carry on over a resume, as the counters they divide do (absent in checkpoints made
        # before they were stored: the rates then count from the resume)
        parts = set(Timing.__dataclass_fields__)
        self.timing = Timing(**{k: float(v) for k, v in data.get("timing", {}).items() if k in parts})
        self.history = {
            "flight_reward": list(data["history"]["flight_reward"]),
            "flight_distance": list(data["history"]["flight_distance"]),
            "flight_passed": list(data["history"].get("flight_passed", [])),  # absent before it was recorded
            "eval": [json.loads(e) for e in data["history"]["eval"]],
        }
        torch.set_rng_state(data["rng"]["torch"])
        if "mirror" in data["rng"]:  # absent in checkpoints made before optim.mirror existed
            self.mirror_rng.set_state(data["rng"]["mirror"])
        if self.vae is not None and "vae" in data["rng"]:  # absent in checkpoints made before it existed
            self.vae_rng.set_state(data["rng"]["vae"])
        self.env.base_env.set_rng_state(data["rng"]["env"])
        self.last_eval = self.history["eval"][-1] if self.history["eval"] else None

    def _latest_or_previous(self) -> dict:
        """``latest.pt``, or ``previous.pt`` (with a warning) when ``latest.pt`` fails its checks."""
        try:
            data = load_checkpoint(self.out / "latest.pt", kind=CHECKPOINT_KIND)
            self._latest_frames = int(data["counters"]["frames"])
            return data
        except CheckpointError as err:
            previous = self.out / "previous.pt"
            if not previous.is_file():
                raise
            data = load_checkpoint(previous, kind=CHECKPOINT_KIND)
            warnings.warn(f"{err}; resuming from {previous} instead", stacklevel=3)
            return data

    def _restore_buffer(self, record) -> None:
        """Fill the buffer from the dump that the checkpoint's ``record`` names; where there is none, or it
        does not match, warn and go on with an empty buffer (the run refills it, as before dumps existed)."""
        if not self.cfg.replay_buffer.checkpoint:
            return
        if self.counters.frames >= self.cfg.collector.total_frames:  # finished: nothing to train, nothing to read
            self._buffer_dump = record.get("dump") if isinstance(record, dict) else None  # kept or not by _finish
            return
        refill = (
            f"the resumed run refills its replay buffer: TD3 and VAE updates wait until it holds "
            f"{self._start_after()} new transitions"
        )
        if record is None:
            warnings.warn(
                f"the checkpoint at {self.counters.frames} frames has no replay buffer dump (written with "
                f"replay_buffer.checkpoint=false, or before buffers were checkpointed); {refill}",
                stacklevel=3,
            )
            return
        try:
            keys_ = rb.buffer_keys(self.spec, n_steps=self.cfg.optim.n_steps, mirror=self.mirror)
            rb.load_buffer(self.buffer, self.out, record, frames=self.counters.frames, keys=keys_)
        except rb.BufferDumpError as err:
            self.buffer = rb.make_replay_buffer(self.cfg.replay_buffer.capacity)  # nothing half-loaded
            named = self.out / str(record.get("dump") if isinstance(record, dict) else "")
            gone = not (named.exists() or named.is_symlink())
            hint = " (a finished run deletes its dump unless replay_buffer.keep_last_dump=true)" if gone else ""
            warnings.warn(f"{err}; {refill}{hint}", stacklevel=3)
            return
        self.buffer_restored = True
        self._buffer_dump = record["dump"]
        self._last_dump = ((self.counters.frames, self._buffer_version), record)

    def _dump_buffer(self) -> dict:
        """Dump the buffer beside ``latest.pt`` (:func:`~torchrl_vaenav.training.buffer_dump.dump_buffer`: written
        atomically, read back and checked), or reuse the last dump when nothing was written into the buffer since
        (the final save after a scheduled one) and it is still there."""
        key = (self.counters.frames, self._buffer_version)
        if self._last_dump is not None and self._last_dump[0] == key:
            last = self.out / self._last_dump[1]["dump"]
            if last.is_dir() and not last.is_symlink():
                return self._last_dump[1]
        record = rb.dump_buffer(self.buffer, self.out, frames=self.counters.frames)
        self._last_dump = (key, record)
        return record

    def save(self, name: str = "latest.pt") -> Path:
        """Write a checkpoint atomically; the one it replaces stays beside it as ``previous.pt`` (unless it holds
        the same frame count, as at the final save right after a scheduled one: then ``previous.pt`` stays).

        ``latest.pt`` is written after a dump of the replay buffer (``replay_buffer.checkpoint``), which it
        names: the dump is complete and checked before the checkpoint that names it exists, and every other dump
        (the one before, an orphan a kill left) is deleted only once the new ``latest.pt`` is on disk. After a
        save one dump is left, the one ``latest.pt`` names; ``previous.pt`` keeps its weights and counters, and a
        resume from it refills the buffer. A kill at any moment leaves ``latest.pt`` with its dump.

        Raises:
            FloatingPointError: a weight is not finite (the run diverged): nothing is written, so the last
                good checkpoint stays intact.
        """
        with self.timing("checkpoint"):
            self._clock()  # a checkpoint written mid-run counts this process's training time so far
            payload = self.state_dict()
            _check_finite(payload, self.counters.frames)
            path = self.out / name
            if name != "latest.pt":
                return save_checkpoint(path, payload, kind=CHECKPOINT_KIND)
            record = self._dump_buffer() if self.cfg.replay_buffer.checkpoint else None
            payload["replay_buffer"] = record
            rotated = path.is_file() and self._latest_frames not in (None, self.counters.frames)
            if rotated:
                _keep_previous(path, self.out / "previous.pt")
            save_checkpoint(path, payload, kind=CHECKPOINT_KIND)
            self._latest_frames = self.counters.frames
            self._buffer_dump = None if record is None else record["dump"]
            # the run folder's largest size: the new dump and the one before are both on disk now
            self._peak_disk_bytes = max(getattr(self, "_peak_disk_bytes", 0), rb.dump_bytes(self.out))
            rb.remove_dumps(self.out, keep={self._buffer_dump} - {None})
            return path

    # ------------------------------------------------------------------------------------ updates
    def _vae_update(self) -> dict:
        entries = [keys.PIXELS, keys.DEPTH]
        sample = sample_entries(self.buffer, self.cfg.vae.batch_size, entries, generator=self.vae_rng).to(self.device)
        # compute, not forward: forward enters TorchRL's process-wide exploration and recurrent modes, and the
        # TD3 updates on the other lane enter them at the same time (VAELoss.compute)
        out = self.vae_loss.compute(sample)
        opt = self.optimizers["vae"]
        opt.zero_grad()
        out["loss"].backward()
        # a non-finite loss or gradient would turn every weight into NaN (and, through the latents, every
        # action): such an update is skipped and counted; many in a row mean the VAE diverged
        norm = torch.nn.utils.get_total_norm([p.grad for p in self.vae.parameters() if p.grad is not None])
        if self._finite("vae", out["loss"], norm):
            opt.step()
        else:
            opt.zero_grad()
        self.counters.vae_updates += 1
        return {f"vae_{k}": v.detach() for k, v in out.items()}

    def _td3_update(self) -> dict:
        sample = sample_entries(self.buffer, self.cfg.replay_buffer.batch_size, self.td3_keys)
        if self.mirror:
            sample = mirror_share(sample, self.spec.state_key, self.cfg.optim.mirror, generator=self.mirror_rng)
        sample = sample.to(self.device)
        q_loss, _ = self.loss.value_loss(sample)
        out = {"loss_qvalue": q_loss.detach()}
        self.counters.td3_updates += 1
        # a non-finite loss or gradient is skipped and counted (_step), as in _vae_update: a step on it would
        # turn the weights, or first the Adam moments, into NaN or inf
        if not self._step("td3", self.optimizers["critic"], q_loss):
            return out
        if self.counters.td3_updates % POLICY_DELAY == 0:
            a_loss, _ = self.loss.actor_loss(sample)
            out["loss_actor"] = a_loss.detach()
            if self._step("td3", self.optimizers["actor"], a_loss):
                self.target.step()
        return out

    def _step(self, part: str, optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> bool:
        """Back-propagate ``loss`` and step ``optimizer`` if the loss and every gradient are finite; else clear
        the gradients and count the update as skipped (:meth:`_finite`). Whether it stepped."""
        optimizer.zero_grad()
        loss.backward()
        grads = [p.grad for group in optimizer.param_groups for p in group["params"] if p.grad is not None]
        # the largest |gradient|: NaN or inf exactly when a gradient holds one (a 2-norm can overflow finite ones)
        if not self._finite(part, loss, torch.nn.utils.get_total_norm(grads, norm_type=math.inf)):
            optimizer.zero_grad()
            return False
        optimizer.step()
        return True

    def _finite(self, part: str, *values: torch.Tensor) -> bool:
        """Whether every value (a loss, a gradient norm) is finite; counts a skipped update and stops a run that
        keeps diverging."""
        if all(bool(torch.isfinite(v)) for v in values):
            self._skipped_in_a_row[part] = 0
            return True
        setattr(self.counters, f"{part}_skipped", getattr(self.counters, f"{part}_skipped") + 1)
        self._skipped_in_a_row[part] += 1
        if self._skipped_in_a_row[part] >= MAX_SKIPPED_IN_A_ROW:
            hint = "try a lower vae.lr or vae.beta" if part == "vae" else "check optim.* (learning rates, noise)"
            raise FloatingPointError(
                f"the {part.upper()} loss or its gradient was not finite for {MAX_SKIPPED_IN_A_ROW} updates in a "
                f"row (at {self.counters.frames} frames): the {part.upper()} diverged; {hint}"
            )
        return False

    def _vae_trainable(self) -> bool:
        frozen_at = self.cfg.vae.freeze_after
        return (
            self.vae is not None and self.cfg.vae.train and (frozen_at is None or self.counters.vae_updates < frozen_at)
        )

    def _refresh(self) -> None:
        with self.timing("refresh"):
            refresh_states(self.buffer, self.vae.encoder, self.spec, frames=self.cfg.model.frames)
        self._buffer_version += 1

    # ------------------------------------------------------------------------------------ eval
    @property
    def eval_env(self):
        """The evaluation env of the configured layout (``None`` before the first evaluation)."""
        return self._eval_envs.get(None)

    def evaluate(self, flights: int, layout: str | None = None) -> dict:
        """Fly ``flights`` deterministic flights from the start line (seeds ``eval.seed``, ``eval.seed + 1``, ...)
        on ``layout`` (default: the configured one) and summarise them."""
        with self.timing("eval"):
            if layout not in self._eval_envs:
                self._eval_envs[layout] = make_env(self.cfg, self.vae, seed=self.cfg.eval.seed, layout=layout)
            seeds = range(self.cfg.eval.seed, self.cfg.eval.seed + flights)
            records = fly_policy(self._eval_envs[layout], self.actor, seeds, progress=False)
            self.last_records = records
            return summarise(records, len(records[0].layout))

    def _periodic_eval(self, flights: int) -> dict:
        """The periodic evaluation: the configured layout, or with ``eval.layouts`` each of those corridors
        (``flights`` flights each), summarised by the mean over them (counts summed) and kept per layout."""
        from torchrl_vaenav.evaluation.metrics import mean_over_corridors  # the report's mean over corridors too

        layouts = self.cfg.eval.layouts
        if layouts is None:
            return self.evaluate(flights)
        by_layout = {name: self.evaluate(flights, layout=name) for name in layouts}
        summary = mean_over_corridors(list(by_layout.values()))
        summary["layouts"] = by_layout
        return summary

    def _eval_and_keep_best(self, flights: int) -> dict:
        summary = self._periodic_eval(flights)
        summary["frames"] = self.counters.frames
        self.last_eval = summary
        self.history["eval"].append(summary)
        for k in ("average_avoidance_rate", "average_distance_m", "success_rate", "side_collisions"):
            self.logger.log(f"eval/{k}", summary[k], self.counters.frames)
            for name, part in summary.get("layouts", {}).items():
                self.logger.log(f"eval/{name}/{k}", part[k], self.counters.frames)
        score = summary["average_avoidance_rate"] + 1e-3 * summary["average_distance_m"]
        if score > self.counters.best_eval:
            self.counters.best_eval = score
            self.best_eval = summary
            self.save("best.pt")
        return summary

    # ------------------------------------------------------------------------------------ loop
    def make_collection(self, total_frames: int, init_random_frames: int = 0) -> WorkerCollection:
        """The collector that :meth:`run` uses (see :func:`make_collector`)."""
        return make_collector(
            self.cfg,
            self.explore,
            env=self.env,
            vae=self.vae,
            device=self.device,
            total_frames=total_frames,
            init_random_frames=init_random_frames,
            frames_done=self.counters.frames,
        )

    def run(self) -> TrainResult:
        cfg, c = self.cfg, self.counters
        if c.frames >= cfg.collector.total_frames:
            return self._finish(interrupted=False)
        # a fresh run, or one resumed with its buffer, goes on with the random initial frames where they
        # stopped; a resumed run that refills its buffer collects with its policy
        continues = c.frames == 0 or self.buffer_restored
        init_random = max(cfg.collector.init_random_frames - c.frames, 0) if continues else 0
        collector = self.make_collection(cfg.collector.total_frames - c.frames, init_random)
        # updates start once the buffer holds the random initial frames (or, after a resume without the
        # buffer, as many frames collected by the current policy); a restored buffer holds them already
        start_after = self._start_after()
        td3_due, vae_due = PerFrame(cfg.optim.utd_ratio), PerFrame(1 / cfg.vae.update_every)
        eval_due = Every(cfg.eval.every_frames, c.frames)
        ckpt_due = Every(cfg.checkpoint_every, c.frames)
        refresh_due = Every(cfg.vae.refresh_every, c.frames)
        n_steps = cfg.optim.n_steps
        bar = self._progress_bar()
        losses: dict = {}
        self._clock_mark = t_collect = time.perf_counter()
        # a first Ctrl-C (or SIGTERM) stops at the next update or batch, never inside one; a second one raises
        with StopOnSignal(on_request=_say_stopping) as stop:
            try:
                for data in collector:
                    self.timing.collect += time.perf_counter() - t_collect
                    data[WORKER] = collector.worker_ids(data)
                    c.frames += rb.store(
                        self.buffer, self._transitions(data).reshape(-1), self.spec, n_steps=n_steps, mirror=self.mirror
                    )
                    self._buffer_version += 1
                    self._anneal(data.numel())
                    data = data.reshape(-1)
                    bar.update(data.numel())
                    self._count_flights(data)
                    if len(self.buffer) >= start_after:
                        losses.update(self._updates(vae_due.earned(data.numel()), td3_due.earned(data.numel()), stop))
                        collector.update_weights()
                    if refresh_due.due(c.frames) and self._vae_trainable():
                        self._refresh()
                    self._log_batch(losses)
                    if eval_due.due(c.frames):
                        self._eval_and_keep_best(cfg.eval.flights)
                    if ckpt_due.due(c.frames):
                        self.save()
                    self._show(bar)
                    t_collect = time.perf_counter()
                    if stop.requested:
                        break
            except KeyboardInterrupt:  # the second signal: a stop was already requested
                pass
            finally:
                self._clock()
                self._clock_mark = None
                bar.close()
                collector.shutdown()
        self.save()
        return self._finish(interrupted=stop.requested)

    def _start_after(self) -> int:
        """Transitions the buffer holds before the first update."""
        cfg = self.cfg
        return max(cfg.collector.init_random_frames, cfg.replay_buffer.batch_size, cfg.vae.batch_size)

    def _anneal(self, frames: int) -> None:
        """Decay the exploration noise by ``frames`` (``collector.exploration_final_scale``) and set the TD3
        learning rates for the frames done (``optim.lr_final_scale``)."""
        if self.cfg.collector.exploration_final_scale is not None:
            self.explore[-1].step(frames)
        final = self.cfg.optim.lr_final_scale
        if final is not None:
            done = min(self.counters.frames / self.cfg.collector.total_frames, 1.0)
            scale = 1.0 - (1.0 - final) * done
            for part, base in (("actor", self.cfg.optim.actor_lr), ("critic", self.cfg.optim.critic_lr)):
                for group in self.optimizers[part].param_groups:
                    group["lr"] = base * scale

    def _transitions(self, data):
        """What a collector batch stores: its transitions, or with ``optim.n_steps`` > 1 their n-step returns."""
        n = self.cfg.optim.n_steps
        return data if n == 1 else rb.n_step_returns(data, gamma=self.cfg.optim.gamma, n_steps=n)

    def _updates(self, vae_earned: int, td3_earned: int, stop) -> dict:
        """A batch's VAE updates, then its TD3 updates; with ``vae.concurrent`` the VAE's run on a second thread
        while the TD3 updates run on this one (each with one torch thread), once the VAE's warm-up is done (the
        TD3 updates wait for it: it ends with a refresh of the states they read); without a warm-up
        (``vae.warmup_updates=0``) from the first batch on."""
        trainable = self._vae_trainable()
        warm = self.counters.vae_warm or not self.cfg.vae.warmup_updates
        if not (self.cfg.vae.concurrent and trainable and warm and vae_earned):
            losses = {**self._vae_phase(vae_earned, stop), **self._td3_phase(td3_earned, stop)}
        else:
            threads = torch.get_num_threads()
            torch.set_num_threads(LANE_THREADS)
            try:
                vae = self._lane().submit(self._vae_phase, vae_earned, stop)
                try:
                    td3 = self._td3_phase(td3_earned, stop)
                finally:
                    vae_losses = vae.result()  # the lane never outlives its batch: a checkpoint may follow
                losses = {**vae_losses, **td3}
            finally:
                torch.set_num_threads(threads)
        if trainable and not self._vae_trainable():  # just frozen: make the whole buffer consistent, once the
            self._refresh()  # TD3 updates that read it are done
        return losses

    def _lane(self) -> concurrent.futures.ThreadPoolExecutor:
        if self._vae_lane is None:
            self._vae_lane = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="vae-updates")
        return self._vae_lane

    def _repeat(self, part: str, update, times: int, stop) -> dict:
        """``update()`` up to ``times`` times (fewer once a stop is requested), timed as ``part``; the last losses."""
        losses: dict = {}
        with self.timing(part):
            for _ in range(times):
                if stop.requested:
                    break
                losses.update(update())
        return losses

    def _td3_phase(self, earned: int, stop) -> dict:
        return self._repeat("td3", self._td3_update, earned, stop)

    def _vae_phase(self, earned: int, stop) -> dict:
        """The VAE's warm-up (once, on the random frames) and the updates ``earned`` by the new frames."""
        losses: dict = {}
        if self.vae is None:
            return losses
        c = self.counters
        if not c.vae_warm and self.cfg.vae.train:
            with self.timing("vae"):
                for _ in range(self.cfg.vae.warmup_updates):
                    losses.update(self._vae_update())
            if self.cfg.vae.warmup_updates:
                self._refresh()
            c.vae_warm = True
        if self._vae_trainable():
            losses.update(self._repeat("vae", self._vae_update, earned, stop))
        return losses

    def _count_flights(self, data) -> None:
        """Each finished training flight: its reward, where it ended and how many obstacles it passed."""
        done = data["next", "done"].reshape(-1)
        for reward, distance, passed in zip(
            data["next", EPISODE_REWARD].reshape(-1)[done].tolist(),
            data["next", keys.DISTANCE].reshape(-1)[done].tolist(),
            data["next", keys.OBSTACLES_PASSED].reshape(-1)[done].tolist(),
            strict=True,
        ):
            c, h = self.counters, self.history
            c.flights += 1
            h["flight_reward"].append(reward)
            h["flight_distance"].append(distance)
            h["flight_passed"].append(int(passed))
            if c.flights % 20 == 0:
                self.logger.log("train/average_reward_of_20_flights", _mean20(h["flight_reward"]), c.frames)
            self.logger.log("train/average_distance_last_20_flights", _mean20(h["flight_distance"]), c.frames)
            self.logger.log("train/flight_distance", distance, c.frames)
            self.logger.log("train/flight_obstacles_passed", int(passed), c.frames)

    def _clock(self) -> None:
        """Add the loop's time since the last call to ``counters.train_seconds`` (nothing outside the loop)."""
        if self._clock_mark is not None:
            now = time.perf_counter()
            self.counters.train_seconds += now - self._clock_mark
            self._clock_mark = now

    def _log_batch(self, losses: dict) -> None:
        c, t = self.counters, self.timing
        self._clock()
        for k, v in losses.items():
            self.logger.log(f"train/{k}", float(v), c.frames)  # one host sync per batch, not per update
        self.logger.log("train/flights", c.flights, c.frames)
        if self.cfg.optim.lr_final_scale is not None:
            self.logger.log("train/actor_lr", self.optimizers["actor"].param_groups[0]["lr"], c.frames)
        self.logger.log("perf/env_frames_per_s", c.frames / max(c.train_seconds, 1e-9), c.frames)
        self.logger.log("perf/td3_updates_per_s", c.td3_updates / max(t.td3, 1e-9), c.frames)
        if self.vae is not None:
            self.logger.log("perf/vae_updates_per_s", c.vae_updates / max(t.vae, 1e-9), c.frames)

    def _progress_bar(self):
        return tqdm(
            total=self.cfg.collector.total_frames,
            initial=self.counters.frames,
            desc=f"{self.cfg.model.name} TD3",
            unit="frame",
            disable=not self.cfg.progress,
            dynamic_ncols=True,
        )

    def _show(self, bar) -> None:
        h = self.history
        bar.set_postfix(
            flights=self.counters.flights,
            dist20=f"{_mean20(h['flight_distance']):.1f}" if h["flight_distance"] else "-",
            rew20=f"{_mean20(h['flight_reward']):.1f}" if h["flight_reward"] else "-",
            eval_R=f"{self.last_eval['average_avoidance_rate']:.2f}" if self.last_eval else "-",
        )

    def _finish(self, *, interrupted: bool) -> TrainResult:
        slots = len(self.env.base_env.sim.layout.obstacles)
        passed = self.history["flight_passed"]
        summary = {
            "counters": counters_record(self.counters),  # best_eval: null while no evaluation scored
            "timing": vars(self.timing),
            # training flights per obstacle slot (1..9): how many got to it, how many passed it
            "training_flights_by_obstacle": obstacle_counts(passed, slots=slots),
            "last_eval": self.last_eval,
            "interrupted": interrupted,
            "hardware": hardware.describe(),
        }
        write_json_atomic(self.out / "summary.json", summary, default=str)
        if passed:
            obstacle_progress(passed, self.out / "training_obstacles.png", slots=slots)
        self.logger.close()
        # a finished run keeps its last dump only when asked to (replay_buffer.keep_last_dump); an interrupted
        # one keeps it for its resume
        keep = interrupted or self.cfg.replay_buffer.keep_last_dump
        rb.remove_dumps(self.out, keep={self._buffer_dump} - {None} if keep else set())
        dump = self.out / self._buffer_dump if keep and self._buffer_dump else None
        return TrainResult(
            self.out,
            self.counters,
            self.timing,
            self.last_eval,
            self.best_eval,
            self.history,
            interrupted,
            buffer_dump=dump if dump is not None and dump.is_dir() else None,
            peak_disk_bytes=getattr(self, "_peak_disk_bytes", None),
        )

    def close(self) -> None:
        if self._vae_lane is not None:
            self._vae_lane.shutdown()
            self._vae_lane = None
        for env in (self.env, *self._eval_envs.values()):
            if env is not None and not env.is_closed:
                env.close()


def _mean20(values: list) -> float:
    return float(np.mean(values[-20:]))


def _prepare_output_dir(out: Path, *, resume: bool) -> Path:
    latest = out / "latest.pt"
    if not resume and latest.is_file():
        raise FileExistsError(
            f"{out} already holds a run ({latest}): pass resume=true to continue it, or choose another output_dir"
        )
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(".*.pt.*.tmp"):  # a checkpoint write that a kill interrupted
        stale.unlink()
    for stale in out.glob(f".{DUMP_PREFIX}*.tmp"):  # a buffer dump that a kill interrupted
        shutil.rmtree(stale)
    return out


def _check_finite(payload: dict, frames: int) -> None:
    """Refuse a checkpoint whose weights or optimizer state (an Adam moment, which a resumed run would step
    with) hold a NaN or an inf."""
    for part in ("actor", "loss", "vae"):
        for name, value in payload.get(part, {}).items():
            if torch.is_tensor(value) and value.is_floating_point() and not bool(torch.isfinite(value).all()):
                raise FloatingPointError(
                    f"{part} weight {name!r} is not finite at {frames} frames: the run diverged; the last good "
                    "checkpoint is kept (check optim.* and vae.*)"
                )
    for part in ("actor_opt", "critic_opt", "vae_opt"):
        for index, state in payload.get(part, {}).get("state", {}).items():
            for name, value in state.items():
                if torch.is_tensor(value) and value.is_floating_point() and not bool(torch.isfinite(value).all()):
                    raise FloatingPointError(
                        f"{part} state {name!r} of parameter {index} is not finite at {frames} frames: the run "
                        "diverged; the last good checkpoint is kept (check optim.* and vae.*)"
                    )


def _keep_previous(latest: Path, previous: Path) -> None:
    """Make ``previous`` the file ``latest`` is now (a hard link swapped in atomically, the folder fsynced; a
    durable copy where the file system has no hard links)."""
    link_atomic(latest, previous)


def _log_flight_video(trainer: Trainer, out: Path) -> Path:
    """``eval.video``: fly the checkpoint the plan reads once from the first test seed, write
    ``<out>/eval/flight.gif`` and log it through the run's logger."""
    from torchrl_vaenav.agent_io import load_agent
    from torchrl_vaenav.evaluation.video import record_flight

    cfg = trainer.cfg
    agent = load_agent(out / CHECKPOINT_FILES[cfg.plan.checkpoint])
    layout, layout_seed = corridor_of(cfg.plan.corridors[0])
    flight = record_flight(
        agent, out / "eval" / "flight.gif", layout=layout, layout_seed=layout_seed, seed=cfg.plan.seed
    )
    return trainer.logger.log_video("eval/flight", flight["path"], trainer.counters.frames)


def train(cfg: TrainConfig) -> TrainResult:
    """Train ``cfg.model.name`` with TD3 (and its VAE); checkpoints and logs go to ``cfg.output_dir``. A finished run
    then flies its test flights (``eval.final_flights`` on each corridor of ``cfg.plan``, :func:`fly_plan`): their
    summaries are ``result.test`` and ``<output_dir>/final_eval.json``."""
    trainer = Trainer(cfg)
    try:
        result = trainer.run()
        if cfg.eval.final_flights and not result.interrupted:
            out = Path(cfg.output_dir)
            result.test = fly_plan(out, cfg.plan, flights=cfg.eval.final_flights, progress=cfg.progress)
            checkpoint = CHECKPOINT_FILES[cfg.plan.checkpoint]
            final = {"checkpoint": checkpoint, "seed": cfg.plan.seed, "corridors": result.test}
            write_json_atomic(out / "final_eval.json", final)
            if cfg.eval.video:
                _log_flight_video(trainer, out)
    finally:
        trainer.close()
    return result
