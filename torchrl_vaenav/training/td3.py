"""One training function for the four models: TorchRL collector, replay buffer, TD3Loss, and the VAE
trained beside it from the same buffer.

Data path per batch: ``Collector`` -> the batch, minus what no loss needs, into a
``TensorDictReplayBuffer`` (pixels and depth once per transition, depth as float16) -> ``utd_ratio``
TD3 updates per frame (critic every update, actor and target networks every second) and one VAE
update per ``vae.update_every`` frames, each from its own buffer sample and with its own optimiser.
The env's ``VAEEncode`` holds the encoder being trained.
"""

from __future__ import annotations

import functools
import json
import math
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torchrl.checkpoint import StopOnSignal
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, InitTracker, RewardSum, TransformedEnv
from torchrl.objectives import SoftUpdate, TD3Loss
from tqdm.auto import tqdm

from torchrl_vaenav import hardware, keys
from torchrl_vaenav.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_vaenav.config import TrainConfig, resolve_device, validate
from torchrl_vaenav.envs import CorridorEnv
from torchrl_vaenav.evaluation import fly_policy, summarise
from torchrl_vaenav.evaluation.records import records_to_json
from torchrl_vaenav.models import ConvVAE, make_agent, make_exploration, model_spec
from torchrl_vaenav.objectives import VAELoss
from torchrl_vaenav.training.collection import WorkerCollection
from torchrl_vaenav.training.logging import RunLogger
from torchrl_vaenav.training.states import IS_INIT, WORKER, refresh_states
from torchrl_vaenav.transforms import make_transforms

CHECKPOINT_KIND = "td3-agent"
POLICY_DELAY = 2  # critic updates per actor (and target) update, as in TD3
MAX_SKIPPED_IN_A_ROW = 50  # non-finite VAE updates in a row before training stops with an error
EPISODE_REWARD = "episode_reward"


def make_base_env(cfg: TrainConfig, seed: int, *, layout=None, layout_seed: int | None = None) -> CorridorEnv:
    """The configured ``CorridorEnv``, without transforms.

    ``layout`` (and ``layout_seed`` for ``"random"``) override the configuration's layout.
    """
    return CorridorEnv(
        seed=seed,
        layout=cfg.env.layout if layout is None else layout,
        layout_seed=layout_seed,
        control_hz=cfg.env.control_hz,
        imu_noise=cfg.env.imu_noise,
        start_jitter=cfg.env.start_jitter,
        max_steps=cfg.env.max_steps,
    )


def make_env(
    cfg: TrainConfig, vae: ConvVAE | None, *, seed: int, layout=None, layout_seed: int | None = None
) -> TransformedEnv:
    """``CorridorEnv`` with the model's state construction, ``InitTracker`` and ``RewardSum``."""
    base = make_base_env(cfg, seed, layout=layout, layout_seed=layout_seed)
    return TransformedEnv(base, make_state_transforms(cfg, vae))


def make_state_transforms(cfg: TrainConfig, vae: ConvVAE | None) -> Compose:
    """The model's state construction followed by ``InitTracker`` and ``RewardSum``."""
    stack = make_transforms(cfg.model.name, vae, frames=cfg.model.frames)
    return Compose(*stack, InitTracker(), RewardSum())


def _make_env_for(cfg: TrainConfig, seed: int, vae: ConvVAE | None) -> TransformedEnv:
    return make_env(cfg, vae, seed=seed)


def loss_keys(model: str) -> list:
    """What TD3Loss reads from a sample."""
    key = model_spec(model).state_key
    return [key, keys.ACTION, ("next", key), ("next", "reward"), ("next", "done"), ("next", "terminated")]


def buffer_keys(model: str) -> list:
    """What the buffer keeps: pixels and depth once, the losses' inputs, episode starts."""
    spec = model_spec(model)
    common = [
        keys.PIXELS,
        keys.DEPTH,
        keys.IMU,
        keys.ACTION,
        IS_INIT,
        WORKER,
        ("next", "reward"),
        ("next", "done"),
        ("next", "terminated"),
    ]
    if spec.uses_vae:
        return [*common, keys.STATE, ("next", keys.STATE)]
    return [*common, ("next", keys.PIXELS)]


def _say_stopping(signal_name: str) -> None:
    print(
        f"\n{signal_name}: stopping at the next safe point to save a checkpoint (send it again to abort)",
        file=sys.stderr,
    )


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


@dataclass
class Timing:
    collect: float = 0.0
    td3: float = 0.0
    vae: float = 0.0
    refresh: float = 0.0
    eval: float = 0.0
    checkpoint: float = 0.0


@dataclass
class TrainResult:
    output_dir: Path
    counters: Counters
    timing: Timing
    last_eval: dict | None
    best_eval: dict | None
    history: dict = field(default_factory=dict)
    interrupted: bool = False


class Trainer:
    """Builds everything from a :class:`~torchrl_vaenav.config.TrainConfig` and runs the loop."""

    def __init__(self, cfg: TrainConfig) -> None:
        self.cfg = validate(cfg)
        self.spec = model_spec(cfg.model.name)
        self.out = Path(cfg.output_dir)
        latest = self.out / "latest.pt"
        if not cfg.resume and latest.is_file():
            raise FileExistsError(
                f"{self.out} already holds a run ({latest}): pass resume=true to continue it, "
                "or choose another output_dir"
            )
        self.out.mkdir(parents=True, exist_ok=True)
        for stale in self.out.glob(".*.pt.*.tmp"):  # a checkpoint write that a kill interrupted
            stale.unlink()
        torch.manual_seed(cfg.seed)  # the env's simulator has its own generator, seeded below
        self.device = resolve_device(cfg.device)  # networks and updates; envs and the buffer stay on the CPU
        self.vae = ConvVAE().to(self.device) if self.spec.uses_vae else None
        self.env = make_env(cfg, self.vae, seed=cfg.seed)
        self.actor, self.qvalue = make_agent(cfg.model.name, self.env.action_spec, frames=cfg.model.frames)
        with torch.no_grad():
            self.actor(self.env.reset())  # materialise shapes
        self.actor.to(self.device)
        self.qvalue.to(self.device)
        self.explore = make_exploration(
            self.actor,
            self.env.action_spec.to(self.device),
            kind=cfg.collector.exploration,
            scale=cfg.collector.exploration_scale,
        ).to(self.device)
        o = cfg.optim
        self.loss = TD3Loss(
            self.actor,
            self.qvalue,
            action_spec=self.env.action_spec,
            num_qvalue_nets=2,
            policy_noise=o.policy_noise,
            noise_clip=o.noise_clip,
            loss_function="l2",
        )
        self.loss.make_value_estimator(gamma=o.gamma)
        self.loss.to(self.device)
        self.target = SoftUpdate(self.loss, tau=o.tau)
        self.actor_opt = torch.optim.Adam(self.loss.actor_network_params.values(True, True), lr=o.actor_lr)
        self.critic_opt = torch.optim.Adam(self.loss.qvalue_network_params.values(True, True), lr=o.critic_lr)
        if self.vae is not None:
            self.vae_loss = VAELoss(self.vae, beta=cfg.vae.beta, far=self.env.base_env.config.far).to(self.device)
            self.vae_opt = torch.optim.Adam(self.vae.parameters(), lr=cfg.vae.lr)
        # no default batch size: TD3 and the VAE sample their own batch sizes from the same buffer
        self.buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.replay_buffer.capacity))
        self.keep = buffer_keys(cfg.model.name)
        self.td3_keys = loss_keys(cfg.model.name)
        self.counters, self.timing = Counters(), Timing()
        self.rewards20: deque = deque(maxlen=20)
        self.distances20: deque = deque(maxlen=20)
        self.history: dict[str, list] = {"flight_reward": [], "flight_distance": [], "eval": []}
        self.last_eval = self.best_eval = None
        self.eval_env = None
        self.last_records: list = []
        self._vae_skipped_in_a_row = 0
        # resume=true continues latest.pt; without one (killed before its first checkpoint) the run starts
        # from scratch and drops the partial logs of the attempt before
        resume_step = None
        if cfg.resume:
            if latest.is_file():
                self._resume()
            resume_step = self.counters.frames
        self.logger = RunLogger(self.out, cfg, resume_step=resume_step)

    # ------------------------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        payload = {
            "model": self.cfg.model.name,
            "config": self.cfg.to_dict(),
            "loss": self.loss.state_dict(),
            "actor": self.actor.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "counters": dict(vars(self.counters)),
            "history": {
                "flight_reward": list(self.history["flight_reward"]),
                "flight_distance": list(self.history["flight_distance"]),
                "eval": [json.dumps(e) for e in self.history["eval"]],
            },
            "rng": {
                "torch": torch.get_rng_state(),
                "env": json.dumps(self.env.base_env.sim._rng.bit_generator.state),
            },
        }
        if self.vae is not None:
            payload["vae"] = self.vae.state_dict()
            payload["vae_hparams"] = self.vae.hparams
            payload["vae_opt"] = self.vae_opt.state_dict()
        return payload

    def save(self, name: str = "latest.pt") -> Path:
        t0 = time.perf_counter()
        path = save_checkpoint(self.out / name, self.state_dict(), kind=CHECKPOINT_KIND)
        self.timing.checkpoint += time.perf_counter() - t0
        return path

    def _resume(self) -> None:
        path = self.out / "latest.pt"
        data = load_checkpoint(path, kind=CHECKPOINT_KIND)
        if data.get("model") != self.cfg.model.name:
            raise CheckpointError(f"{path} holds a {data.get('model')!r} agent, not {self.cfg.model.name!r}")
        try:
            self.loss.load_state_dict(data["loss"])
            self.actor.load_state_dict(data["actor"])
            self.actor_opt.load_state_dict(data["actor_opt"])
            self.critic_opt.load_state_dict(data["critic_opt"])
            if self.vae is not None:
                self.vae.load_state_dict(data["vae"])
                self.vae_opt.load_state_dict(data["vae_opt"])
        except (KeyError, RuntimeError, ValueError) as err:
            raise CheckpointError(f"{path} does not match this configuration: {err}") from None
        self.counters = Counters(**data["counters"])
        self.history = {
            "flight_reward": list(data["history"]["flight_reward"]),
            "flight_distance": list(data["history"]["flight_distance"]),
            "eval": [json.loads(e) for e in data["history"]["eval"]],
        }
        self.rewards20.extend(self.history["flight_reward"][-20:])
        self.distances20.extend(self.history["flight_distance"][-20:])
        torch.set_rng_state(data["rng"]["torch"])
        self.env.base_env.sim._rng.bit_generator.state = json.loads(data["rng"]["env"])
        self.last_eval = self.history["eval"][-1] if self.history["eval"] else None

    # ------------------------------------------------------------------------------------ updates
    def _sample(self, batch_size: int, wanted: list):
        """A batch of only the ``wanted`` entries: indices from the buffer's sampler, then a gather of
        those entries alone (a full row carries ~64 KB of pixels and depth that TD3 does not read)."""
        index, _ = self.buffer.sampler.sample(self.buffer.storage, batch_size)
        return self.buffer.storage._storage.select(*wanted)[index].to(self.device)

    def _vae_update(self) -> dict:
        sample = self._sample(self.cfg.vae.batch_size, [keys.PIXELS, keys.DEPTH])
        out = self.vae_loss(sample)
        self.vae_opt.zero_grad()
        out["loss"].backward()
        # a non-finite loss or gradient would turn every weight into NaN (and, through the latents, every
        # action): such an update is skipped and counted; many in a row mean the VAE diverged
        norm = torch.nn.utils.get_total_norm([p.grad for p in self.vae.parameters() if p.grad is not None])
        if not (torch.isfinite(out["loss"]) and torch.isfinite(norm)):
            self.vae_opt.zero_grad()
            self.counters.vae_skipped += 1
            self._vae_skipped_in_a_row += 1
            if self._vae_skipped_in_a_row >= MAX_SKIPPED_IN_A_ROW:
                raise FloatingPointError(
                    f"the VAE loss or its gradient was not finite for {MAX_SKIPPED_IN_A_ROW} updates in a row "
                    f"(at {self.counters.frames} frames): the VAE diverged; try a lower vae.lr or vae.beta"
                )
        else:
            self.vae_opt.step()
            self._vae_skipped_in_a_row = 0
        self.counters.vae_updates += 1
        return {f"vae_{k}": v.item() for k, v in out.items()}

    def _td3_update(self) -> dict:
        sample = self._sample(self.cfg.replay_buffer.batch_size, self.td3_keys)
        q_loss, _ = self.loss.value_loss(sample)
        self.critic_opt.zero_grad()
        q_loss.backward()
        self.critic_opt.step()
        out = {"loss_qvalue": q_loss.item()}
        self.counters.td3_updates += 1
        if self.counters.td3_updates % POLICY_DELAY == 0:
            a_loss, _ = self.loss.actor_loss(sample)
            self.actor_opt.zero_grad()
            a_loss.backward()
            self.actor_opt.step()
            self.target.step()
            out["loss_actor"] = a_loss.item()
        return out

    def _vae_trainable(self) -> bool:
        frozen_at = self.cfg.vae.freeze_after
        return self.vae is not None and (frozen_at is None or self.counters.vae_updates < frozen_at)

    def _refresh(self) -> None:
        t0 = time.perf_counter()
        refresh_states(self.buffer, self.vae.encoder, self.cfg.model.name, frames=self.cfg.model.frames)
        self.timing.refresh += time.perf_counter() - t0

    # ------------------------------------------------------------------------------------ eval
    def evaluate(self, flights: int) -> dict:
        t0 = time.perf_counter()
        if self.eval_env is None:
            self.eval_env = make_env(self.cfg, self.vae, seed=self.cfg.eval.seed)
        seeds = range(self.cfg.eval.seed, self.cfg.eval.seed + flights)
        records = fly_policy(self.eval_env, self.actor, seeds, progress=False)
        self.last_records = records
        summary = summarise(records, len(records[0].layout))
        self.timing.eval += time.perf_counter() - t0
        return summary

    # ------------------------------------------------------------------------------------ loop
    def _episodes(self, data) -> None:
        done = data["next", "done"].reshape(-1)
        for reward, distance in zip(
            data["next", EPISODE_REWARD].reshape(-1)[done].tolist(),
            data["next", keys.DISTANCE].reshape(-1)[done].tolist(),
            strict=True,
        ):
            self.counters.flights += 1
            self.rewards20.append(reward)
            self.distances20.append(distance)
            self.history["flight_reward"].append(reward)
            self.history["flight_distance"].append(distance)
            if self.counters.flights % 20 == 0:
                self.logger.log(
                    "train/average_reward_of_20_flights", float(np.mean(self.rewards20)), self.counters.frames
                )
            self.logger.log(
                "train/average_distance_last_20_flights", float(np.mean(self.distances20)), self.counters.frames
            )

    def run(self) -> TrainResult:
        cfg, c = self.cfg, self.counters
        remaining = cfg.collector.total_frames - c.frames
        if remaining <= 0:
            return self._finish(interrupted=False)
        init_random = cfg.collector.init_random_frames if c.frames == 0 else 0
        collector = self.make_collection(remaining, init_random)
        # updates start once the buffer holds the random initial frames (or, after a resume, as many
        # frames collected by the current policy)
        start_after = max(cfg.collector.init_random_frames, cfg.replay_buffer.batch_size, cfg.vae.batch_size)
        vae_credit, td3_credit = 0.0, 0.0
        next_eval = (c.frames // cfg.eval.every_frames + 1) * cfg.eval.every_frames
        next_ckpt = (c.frames // cfg.checkpoint_every + 1) * cfg.checkpoint_every
        next_refresh = None
        if cfg.vae.refresh_every is not None:
            next_refresh = (c.frames // cfg.vae.refresh_every + 1) * cfg.vae.refresh_every
        bar = tqdm(
            total=cfg.collector.total_frames,
            initial=c.frames,
            desc=f"{cfg.model.name} TD3",
            unit="frame",
            disable=not cfg.progress,
            dynamic_ncols=True,
        )
        t_loop = time.perf_counter()
        t_collect = time.perf_counter()
        losses: dict = {}
        # a first Ctrl-C (or SIGTERM) stops at the next update or batch, never inside one; a second one raises
        with StopOnSignal(on_request=_say_stopping) as stop:
            try:
                for data in collector:
                    self.timing.collect += time.perf_counter() - t_collect
                    data[WORKER] = collector.worker_ids(data)
                    data = data.reshape(-1)
                    c.frames += data.numel()
                    bar.update(data.numel())
                    store = data.select(*self.keep)
                    store[keys.DEPTH] = store[keys.DEPTH].half()
                    self.buffer.extend(store)
                    self._episodes(data)
                    if len(self.buffer) >= start_after:
                        if self.vae is not None and not c.vae_warm:
                            t0 = time.perf_counter()
                            for _ in range(cfg.vae.warmup_updates):
                                losses.update(self._vae_update())
                            self.timing.vae += time.perf_counter() - t0
                            if cfg.vae.warmup_updates:
                                self._refresh()
                            c.vae_warm = True
                        if self._vae_trainable():
                            t0 = time.perf_counter()
                            vae_credit += data.numel() / cfg.vae.update_every
                            while vae_credit >= 1 and not stop.requested:
                                losses.update(self._vae_update())
                                vae_credit -= 1
                            self.timing.vae += time.perf_counter() - t0
                            if not self._vae_trainable():  # just frozen: make the whole buffer consistent
                                self._refresh()
                        t0 = time.perf_counter()
                        td3_credit += data.numel() * cfg.optim.utd_ratio
                        while td3_credit >= 1 and not stop.requested:
                            losses.update(self._td3_update())
                            td3_credit -= 1
                        self.timing.td3 += time.perf_counter() - t0
                        collector.update_weights()
                    if next_refresh is not None and c.frames >= next_refresh and self._vae_trainable():
                        self._refresh()
                        next_refresh += cfg.vae.refresh_every
                    self._log_step(losses, t_loop)
                    if c.frames >= next_eval:
                        self._eval_and_keep_best(cfg.eval.flights)
                        next_eval += cfg.eval.every_frames
                    if c.frames >= next_ckpt:
                        self.save()
                        next_ckpt += cfg.checkpoint_every
                    bar.set_postfix(
                        flights=c.flights,
                        dist20=f"{np.mean(self.distances20):.1f}" if self.distances20 else "-",
                        rew20=f"{np.mean(self.rewards20):.1f}" if self.rewards20 else "-",
                        eval_R=f"{self.last_eval['average_avoidance_rate']:.2f}" if self.last_eval else "-",
                    )
                    t_collect = time.perf_counter()
                    if stop.requested:
                        break
            except KeyboardInterrupt:  # the second signal: a stop was already requested
                pass
            finally:
                c.train_seconds += time.perf_counter() - t_loop
                bar.close()
                collector.shutdown()
        self.save()
        return self._finish(interrupted=stop.requested)

    def make_collection(self, total_frames: int, init_random_frames: int = 0) -> WorkerCollection:
        """The collector over ``collector.num_workers`` envs that :meth:`run` uses (see ``training.collection``)."""
        cc = self.cfg.collector
        common = dict(
            frames_per_batch=cc.frames_per_batch, total_frames=total_frames, init_random_frames=init_random_frames
        )
        if cc.num_workers == 1 and cc.backend == "local":
            return WorkerCollection(
                self.explore, env=self.env, vae=self.vae, seeds=[self.cfg.seed], device=self.device, **common
            )
        # one seed per worker, fresh after a resume (the workers' generators are not checkpointed)
        seeds = np.random.SeedSequence([self.cfg.seed, self.counters.frames]).generate_state(cc.num_workers)
        return WorkerCollection(
            self.explore,
            make_base_env=functools.partial(make_base_env, self.cfg),
            make_env=functools.partial(_make_env_for, self.cfg),
            transforms=functools.partial(make_state_transforms, self.cfg, self.vae),
            vae=self.vae,
            seeds=[int(s) for s in seeds],
            backend=cc.backend,
            encode=cc.encode,
            device=self.device,
            **common,
        )

    def _log_step(self, losses: dict, t_loop: float) -> None:
        c = self.counters
        elapsed = max(time.perf_counter() - t_loop, 1e-9)
        for k, v in losses.items():
            self.logger.log(f"train/{k}", v, c.frames)
        self.logger.log("train/flights", c.flights, c.frames)
        self.logger.log("perf/env_frames_per_s", c.frames / (c.train_seconds + elapsed), c.frames)
        self.logger.log("perf/td3_updates_per_s", c.td3_updates / max(self.timing.td3, 1e-9), c.frames)
        if self.vae is not None:
            self.logger.log("perf/vae_updates_per_s", c.vae_updates / max(self.timing.vae, 1e-9), c.frames)

    def _eval_and_keep_best(self, flights: int) -> dict:
        summary = self.evaluate(flights)
        summary["frames"] = self.counters.frames
        self.last_eval = summary
        self.history["eval"].append(summary)
        for k in ("average_avoidance_rate", "average_distance_m", "success_rate", "side_collisions"):
            self.logger.log(f"eval/{k}", summary[k], self.counters.frames)
        score = summary["average_avoidance_rate"] + 1e-3 * summary["average_distance_m"]
        if score > self.counters.best_eval:
            self.counters.best_eval = score
            self.best_eval = summary
            self.save("best.pt")
        return summary

    def _finish(self, *, interrupted: bool) -> TrainResult:
        (self.out / "summary.json").write_text(
            json.dumps(
                {
                    "counters": vars(self.counters),
                    "timing": vars(self.timing),
                    "last_eval": self.last_eval,
                    "interrupted": interrupted,
                    "hardware": hardware.describe(),
                },
                indent=2,
                default=str,
            )
        )
        self.logger.close()
        return TrainResult(
            self.out, self.counters, self.timing, self.last_eval, self.best_eval, self.history, interrupted
        )

    def close(self) -> None:
        for env in (self.env, self.eval_env):
            if env is not None and not env.is_closed:
                env.close()


def train(cfg: TrainConfig) -> TrainResult:
    """Train ``cfg.model.name`` with TD3 (and its VAE); checkpoints and logs go to ``cfg.output_dir``."""
    trainer = Trainer(cfg)
    try:
        result = trainer.run()
        if cfg.eval.final_flights and not result.interrupted:
            final = trainer.evaluate(cfg.eval.final_flights)
            out = Path(cfg.output_dir)
            (out / "final_eval.json").write_text(json.dumps(final, indent=2))
            # every flight's record, as recipes/evaluate.py writes them: a sweep's runs go straight into
            # recipes/report.py --collect
            layout = cfg.env.layout if isinstance(cfg.env.layout, str) else "-".join(map(str, cfg.env.layout))
            (out / "eval").mkdir(exist_ok=True)
            (out / "eval" / f"{layout}.records.json").write_text(
                records_to_json({cfg.model.name: trainer.last_records})
            )
            result.last_eval = final
    finally:
        trainer.close()
    return result
