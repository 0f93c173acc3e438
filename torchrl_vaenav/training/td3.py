"""One training function for the four models: TorchRL collector, replay buffer, TD3Loss, and the VAE
trained beside it from the same buffer.

Read as TorchRL's ``sota-implementations/td3``: ``make_*`` factories build every part from a
:class:`~torchrl_vaenav.config.TrainConfig`, then :meth:`Trainer.run` is the loop, top to bottom. What it calls
lives beside: the update lanes in :mod:`~torchrl_vaenav.training.lanes`, the schedules in
:mod:`~torchrl_vaenav.training.schedules`, counters, history and logging in
:mod:`~torchrl_vaenav.training.bookkeeping`, checkpoints and resume (with the replay buffer's dump) in
:mod:`~torchrl_vaenav.training.run_checkpoint`.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path

import numpy as np
import torch
from torchrl.checkpoint import StopOnSignal
from torchrl.data import TensorDictReplayBuffer
from torchrl.objectives import SoftUpdate, TD3Loss

from torchrl_vaenav.agent_io import CHECKPOINT_KIND
from torchrl_vaenav.checkpoint import load_vae, write_json_atomic
from torchrl_vaenav.config import TrainConfig, corridor_of, layout_mix, resolve_device, selection_score, validate
from torchrl_vaenav.envs.factory import make_base_env, make_env, make_state_transforms
from torchrl_vaenav.evaluation import fly_policy, summarise
from torchrl_vaenav.evaluation.metrics import mean_over_corridors
from torchrl_vaenav.evaluation.plan import CHECKPOINT_FILES, fly_check, fly_plan
from torchrl_vaenav.models import ConvVAE, ModelSpec, make_agent, make_exploration, model_spec, resolve_trunk
from torchrl_vaenav.objectives import CompiledTD3Loss, SharedTrunkTD3Loss, VAELoss
from torchrl_vaenav.plan_config import expand_corridors
from torchrl_vaenav.run_logs import RunLogger
from torchrl_vaenav.sim.layouts import DRAWN_LAYOUTS
from torchrl_vaenav.training import buffer as rb
from torchrl_vaenav.training.bookkeeping import (
    Clock,
    Counters,
    History,
    Timing,
    TrainResult,
    count_flights,
    log_batch,
    log_eval,
    log_flight_video,
    progress_bar,
    say_stopping,
    show_progress,
    write_summary,
)
from torchrl_vaenav.training.buffer import WORKER
from torchrl_vaenav.training.collection import WorkerCollection
from torchrl_vaenav.training.lanes import lane_generator, make_lanes
from torchrl_vaenav.training.run_checkpoint import (
    RunCheckpoints,
    load_trainer_state,
    prepare_output_dir,
    resume,
    trainer_state,
)
from torchrl_vaenav.training.schedules import Annealing, Every, PerFrame, start_after

__all__ = [
    "CHECKPOINT_KIND",
    "TrainResult",
    "Trainer",
    "make_collector",
    "make_loss",
    "make_optimizers",
    "make_td3_agent",
    "make_vae",
    "make_vae_loss",
    "train",
]


# ------------------------------------------------------------------------------------------- factories
def make_vae(cfg: TrainConfig, device: torch.device) -> ConvVAE | None:
    """The VAE trained beside TD3 (fresh, or ``vae.init``'s), or ``None`` for a model that reads pixels."""
    if not model_spec(cfg.model.name).uses_vae:
        return None
    return (ConvVAE() if cfg.vae.init is None else load_vae(cfg.vae.init)).to(device)


def make_td3_agent(cfg: TrainConfig, env, device: torch.device):
    """``(actor, qvalue, exploration policy)`` on ``device``, shapes materialised on one reset of ``env``."""
    actor, qvalue = make_agent(cfg.model.name, env.action_spec, frames=cfg.model.frames, trunk=cfg.model.trunk)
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
    :class:`~torchrl_vaenav.objectives.CompiledTD3Loss` (the same losses as compiled tensor functions), or for a
    shared front (``model.trunk``, mobilenet's default) :class:`~torchrl_vaenav.objectives.SharedTrunkTD3Loss`, and
    its ``SoftUpdate``."""
    o = cfg.optim
    spec = model_spec(cfg.model.name)
    common = dict(action_spec=action_spec, num_qvalue_nets=2, policy_noise=o.policy_noise, noise_clip=o.noise_clip)
    if resolve_trunk(cfg.model.name, cfg.model.trunk) == "shared":
        loss = SharedTrunkTD3Loss(actor, qvalue, loss_function="l2", **common)
    elif o.compile:
        loss = CompiledTD3Loss(actor, qvalue, loss_function="l2", compile=True, **common)
    else:
        loss = TD3Loss(actor, qvalue, loss_function="l2", deactivate_vmap=not spec.vmap_critics, **common)
    loss.make_value_estimator(gamma=o.gamma)
    loss.to(device)
    return loss, SoftUpdate(loss, tau=o.tau)


def make_optimizers(cfg: TrainConfig, loss: TD3Loss, vae: ConvVAE | None) -> dict[str, torch.optim.Optimizer]:
    """One Adam per part: ``actor``, ``critic`` and (for the VAE models) ``vae``; fused (one kernel over all the
    parameters, on the CPU as on CUDA): a sixth of the for-loop Adam's time per step for the stm critics. A shared
    front (``SharedTrunkTD3Loss``) is stepped by the critic's."""
    o = cfg.optim
    shared = isinstance(loss, SharedTrunkTD3Loss)
    critic = loss.critic_parameters() if shared else loss.qvalue_network_params.values(True, True)
    optimizers = {
        "actor": torch.optim.Adam(loss.actor_network_params.values(True, True), lr=o.actor_lr, fused=True),
        "critic": torch.optim.Adam(critic, lr=o.critic_lr, fused=True),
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
        make_base_env=functools.partial(make_base_env, cfg, training=True, frames=frames_done),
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


def make_vae_loss(cfg: TrainConfig, vae: ConvVAE | None, env, generator: torch.Generator, device) -> VAELoss | None:
    """The VAE's loss (depth reconstruction + KL), drawing its posterior samples from ``generator``."""
    if vae is None:
        return None
    far = env.base_env.config.far
    loss = VAELoss(vae, beta=cfg.vae.beta, far=far, depth_range=cfg.vae.depth_range, generator=generator)
    return loss.to(device)


# ------------------------------------------------------------------------------------------- trainer
class Trainer:
    """Builds everything from a :class:`~torchrl_vaenav.config.TrainConfig` with the ``make_*`` factories and
    runs the loop (:meth:`run`): the update lanes (``lanes``, :mod:`~torchrl_vaenav.training.lanes`), the
    bookkeeping (``counters``, ``timing``, ``history``) and the run folder's checkpoints (``checkpoints``,
    :mod:`~torchrl_vaenav.training.run_checkpoint`)."""

    def __init__(self, cfg: TrainConfig) -> None:
        self.cfg = cfg = validate(cfg)
        self.spec: ModelSpec = model_spec(cfg.model.name)
        self.out = prepare_output_dir(Path(cfg.output_dir), resume=cfg.resume)
        torch.manual_seed(cfg.seed)  # the env's simulator has its own generator, seeded by make_env
        self.device = resolve_device(cfg.device)  # networks and updates; envs and the buffer stay on the CPU
        self.vae = make_vae(cfg, self.device)
        self.env = make_env(cfg, self.vae, seed=cfg.seed, training=True)
        self.actor, self.qvalue, self.explore = make_td3_agent(cfg, self.env, self.device)
        self.loss, self.target = make_loss(cfg, self.actor, self.qvalue, self.env.action_spec, self.device)
        self.optimizers = make_optimizers(cfg, self.loss, self.vae)
        self.vae_rng, self.mirror_rng = lane_generator(cfg.seed, "vae"), lane_generator(cfg.seed, "mirror")
        self.vae_loss = make_vae_loss(cfg, self.vae, self.env, self.vae_rng, self.device)
        self.buffer: TensorDictReplayBuffer = rb.make_replay_buffer(cfg.replay_buffer.capacity)
        self.mirror = cfg.optim.mirror > 0  # the training env builds state_mirror, the buffer keeps it
        self.counters, self.timing, self.history = Counters(), Timing(), History()
        self.clock = Clock(self.counters)
        self.annealing = Annealing.of(cfg, self.explore, self.optimizers)
        self.checkpoints = RunCheckpoints(self.out)
        self.last_eval = self.best_eval = None
        self._eval_envs: dict = {}  # layout (None: the configured one) -> its evaluation env, built when first flown
        self.last_records: list = []
        self.buffer_restored = False  # resumed with the buffer of its checkpoint
        # resume=true continues latest.pt; without one (killed before its first checkpoint) the run starts
        # from scratch and drops the partial logs of the attempt before
        if cfg.resume and (self.out / "latest.pt").is_file():
            resume(self)
        # the training resets' mix where the run stands (env.curriculum's stage); the loop moves on to the next
        self.layout_mix = layout_mix(cfg.env, self.counters.frames)
        self.env.base_env.set_layout_mix(*self.layout_mix)
        self.lanes = make_lanes(cfg, self)  # over the buffer the resume left
        self.logger = RunLogger(self.out, cfg, resume_step=self.counters.frames if cfg.resume else None)

    def state_dict(self) -> dict:
        return trainer_state(self)

    def load_state_dict(self, data: dict) -> None:
        """Continue from a :meth:`state_dict` (a ``latest.pt`` of this configuration's model, of any version)."""
        load_trainer_state(self, data)

    def save(self, name: str = "latest.pt") -> Path:
        """Write a checkpoint atomically (:meth:`RunCheckpoints.save`: ``latest.pt`` after a dump of the replay
        buffer, the one it replaces kept as ``previous.pt``); ``FloatingPointError`` where a weight is not finite."""
        with self.timing("checkpoint"):
            self.clock.tick()  # a checkpoint written mid-run counts this process's training time so far
            buffer = self.buffer if self.cfg.replay_buffer.checkpoint else None
            return self.checkpoints.save(self.state_dict(), name, frames=self.counters.frames, buffer=buffer)

    # ------------------------------------------------------------------------------------ eval
    @property
    def eval_env(self):
        """The evaluation env of the configured layout (``None`` before the first evaluation)."""
        return self._eval_envs.get(None)

    def acting(self, acting: bool = True) -> None:
        """Put the networks in the mode for flying (``acting=True``: collection, evaluation) or for the TD3 updates.

        Flying runs them in eval mode, the updates in train mode: MobileNetV2's BatchNorm layers then fly on their
        running statistics, as the checkpoint's test flights do (:func:`~torchrl_vaenav.agent_io.load_agent`), and
        train on the statistics of each batch (the acting convention of DrQ-v2's ``eval_mode``). In train mode each
        frame would be normalised by its own statistics: the same mobilenet weights passed O1 in 0 of 10 flights in
        train mode and in 61 of 100 in eval mode (``results/study/mobilenet_paper_budget__0``). The VAE models have
        no BatchNorm or dropout, so for them the modes compute the same."""
        for module in (self.explore, self.qvalue, self.loss):
            module.train(not acting)

    def evaluate(self, flights: int, layout: str | None = None) -> dict:
        """Fly ``flights`` deterministic flights from the start line (seeds ``eval.seed``, ``eval.seed + 1``, ...)
        on the corridor ``layout`` (default: the configured one; ``random`` / ``shuffled``: drawn anew at every
        flight; or a fixed corridor :func:`~torchrl_vaenav.config.corridor_of` reads: ``train``, ``7-5-8``,
        ``random-3001``) and summarise them, with the networks in the mode for flying (:meth:`acting`)."""
        self.acting()
        with self.timing("eval"):
            if layout not in self._eval_envs:
                shape, layout_seed = (layout, None) if layout in (None, *DRAWN_LAYOUTS) else corridor_of(layout)
                self._eval_envs[layout] = make_env(
                    self.cfg, self.vae, seed=self.cfg.eval.seed, layout=shape, layout_seed=layout_seed
                )
            seeds = range(self.cfg.eval.seed, self.cfg.eval.seed + flights)
            records = fly_policy(self._eval_envs[layout], self.actor, seeds, progress=False)
            self.last_records = records
            return summarise(records, len(records[0].layout))

    def _periodic_eval(self, flights: int) -> dict:
        """The periodic evaluation: the configured layout, or with ``eval.layouts`` each of those corridors
        (``flights`` flights each), summarised by the mean over them (counts summed) and kept per layout."""
        layouts = self.cfg.eval.layouts
        if layouts is None:
            return self.evaluate(flights)
        by_layout = {n: self.evaluate(flights, layout=n) for n in expand_corridors(layouts, name="eval.layouts")}
        return {**mean_over_corridors(list(by_layout.values())), "layouts": by_layout}

    def _eval_and_keep_best(self, flights: int) -> dict:
        summary = {**self._periodic_eval(flights), "frames": self.counters.frames}
        self.last_eval = summary
        self.history.eval.append(summary)
        log_eval(self.logger, summary, self.counters.frames)
        score = selection_score(summary, self.cfg.eval.select)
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
        """Per collector batch: store it, anneal, run the updates it earned (:meth:`Lanes.run`) and send the new
        weights to the collector's workers, then what is due: a refresh of the buffer's states, an evaluation, a
        checkpoint. A first Ctrl-C (or SIGTERM) stops at the next update or batch, never inside one, and saves;
        a second one raises."""
        cfg, c = self.cfg, self.counters
        if c.frames >= cfg.collector.total_frames:
            return self._finish(interrupted=False)
        # a fresh run, or one resumed with its buffer, goes on with the random initial frames where they
        # stopped; a resumed run that refills its buffer collects with its policy
        continues = c.frames == 0 or self.buffer_restored
        init_random = max(cfg.collector.init_random_frames - c.frames, 0) if continues else 0
        self.acting()  # before the collector exists: workers in other processes copy the policy in this mode
        collector = self.make_collection(cfg.collector.total_frames - c.frames, init_random)
        # updates start once the buffer holds the random initial frames (or, after a resume without the
        # buffer, as many frames collected by the current policy); a restored buffer holds them already
        first_update = start_after(cfg)
        td3_due, vae_due = PerFrame(cfg.optim.utd_ratio), PerFrame(1 / cfg.vae.update_every)
        eval_due, ckpt_due = Every(cfg.eval.every_frames, c.frames), Every(cfg.checkpoint_every, c.frames)
        refresh_due = Every(cfg.vae.refresh_every, c.frames)
        bar = progress_bar(cfg, c.frames)
        losses: dict = {}
        t_collect = self.clock.start()
        with StopOnSignal(on_request=say_stopping) as stop:
            try:
                for data in collector:
                    self.timing.collect += time.perf_counter() - t_collect
                    data[WORKER] = collector.worker_ids(data)
                    transitions = self._transitions(data).reshape(-1)
                    c.frames += rb.store(
                        self.buffer, transitions, self.spec, n_steps=cfg.optim.n_steps, mirror=self.mirror
                    )
                    self.checkpoints.wrote()
                    self.annealing.step(data.numel(), c.frames)
                    self._follow_curriculum(collector, bar)
                    data = data.reshape(-1)
                    bar.update(data.numel())
                    count_flights(data, c, self.history, self.logger)
                    if len(self.buffer) >= first_update:
                        self.acting(False)
                        losses.update(self.lanes.run(vae_due.earned(data.numel()), td3_due.earned(data.numel()), stop))
                        self.acting()
                        collector.update_weights()
                    if refresh_due.due(c.frames) and self.lanes.vae_trainable():
                        self.lanes.vae.refresh()
                    self.clock.tick()
                    log_batch(
                        self.logger, losses, c, self.timing, lr=self.annealing.actor_lr(), vae=self.vae is not None
                    )
                    if eval_due.due(c.frames):
                        self._eval_and_keep_best(cfg.eval.flights)
                    if ckpt_due.due(c.frames):
                        self.save()
                    show_progress(bar, c, self.history, self.last_eval)
                    t_collect = time.perf_counter()
                    if stop.requested:
                        break
            except KeyboardInterrupt:  # the second signal: a stop was already requested
                pass
            finally:
                self.clock.stop()
                bar.close()
                collector.shutdown()
        self.save()
        return self._finish(interrupted=stop.requested)

    def _follow_curriculum(self, collector: WorkerCollection, bar) -> None:
        """Move the training envs on to ``env.curriculum``'s stage of the frames done (from their next resets)."""
        mix = layout_mix(self.cfg.env, self.counters.frames)
        if mix != self.layout_mix:
            collector.set_layout_mix(*mix)
            self.layout_mix = mix
            bar.write(
                f"env.curriculum: from {self.counters.frames} frames the training resets fly the train corridor at "
                f"a share {mix[0]:g} and shuffled corridors at {mix[1]:g}"
            )

    def _transitions(self, data):
        """What a collector batch stores: its transitions, or with ``optim.n_steps`` > 1 their n-step returns."""
        n = self.cfg.optim.n_steps
        return data if n == 1 else rb.n_step_returns(data, gamma=self.cfg.optim.gamma, n_steps=n)

    def _finish(self, *, interrupted: bool) -> TrainResult:
        slots = len(self.env.base_env.sim.layout.obstacles)
        write_summary(self.out, self.counters, self.timing, self.history, self.last_eval, interrupted, slots=slots)
        self.logger.close()
        # a finished run keeps its last dump only when asked to (replay_buffer.keep_last_dump); an interrupted
        # one keeps it for its resume
        dump = self.checkpoints.finish(keep=interrupted or self.cfg.replay_buffer.keep_last_dump)
        return TrainResult(
            self.out, self.counters, self.timing, self.last_eval, self.best_eval, self.history, interrupted,
            buffer_dump=dump, peak_disk_bytes=self.checkpoints.peak_disk_bytes,
        )  # fmt: skip

    def close(self) -> None:
        self.lanes.close()
        for env in (self.env, *self._eval_envs.values()):
            if env is not None and not env.is_closed:
                env.close()


def train(cfg: TrainConfig) -> TrainResult:
    """Train ``cfg.model.name`` with TD3 (and its VAE); checkpoints and logs go to ``cfg.output_dir``. A finished run
    then flies its test flights (``eval.final_flights`` on each corridor of ``cfg.plan``, :func:`fly_plan`) and its
    check corridors (``plan.check``, :func:`fly_check`): the tests' summaries are ``result.test``, both are in
    ``<output_dir>/final_eval.json``."""
    trainer = Trainer(cfg)
    try:
        result = trainer.run()
        if cfg.eval.final_flights and not result.interrupted:
            out, e = Path(cfg.output_dir), cfg.eval
            result.test = fly_plan(
                out, cfg.plan, flights=e.final_flights, progress=cfg.progress, workers=e.final_workers
            )
            check = fly_check(out, cfg.plan, progress=cfg.progress, workers=e.final_workers)
            checkpoint = CHECKPOINT_FILES[cfg.plan.checkpoint]
            final = {"checkpoint": checkpoint, "seed": cfg.plan.seed, "corridors": result.test, "check": check}
            write_json_atomic(out / "final_eval.json", final)
            if cfg.eval.video:
                log_flight_video(cfg, trainer.logger, out, trainer.counters.frames)
    finally:
        trainer.close()
    return result
