"""The update lanes: TD3's and the VAE's, each from its own buffer sample and with its own optimiser.

A collector batch earns both lanes their updates (:class:`~torchrl_vaenav.training.schedules.PerFrame`);
:meth:`Lanes.run` runs the VAE's (its warm-up first, once) and then the TD3's, or with ``vae.concurrent`` the
VAE's on a second thread beside the TD3's on this one, :data:`LANE_THREADS` torch threads each. An update whose
loss or gradient is not finite is skipped and counted (:class:`Skips`); :data:`MAX_SKIPPED_IN_A_ROW` in a row
stop the run.

Each lane's random draws that a plain TD3 run does not make come from a generator of its own
(:func:`lane_generator`): the VAE's batches and posterior samples, so a run is the same whether its VAE updates
run beside the TD3 updates or after them; the mirrored share of a TD3 batch, so the TD3 noise draws are those of a
run without ``optim.mirror``.
"""

from __future__ import annotations

import concurrent.futures
import math
from collections.abc import Callable

import torch

from torchrl_vaenav import keys
from torchrl_vaenav.training.bookkeeping import Counters, Timing
from torchrl_vaenav.training.buffer import loss_keys, refresh_states, sample_entries
from torchrl_vaenav.transforms.mirror import mirror_share

__all__ = [
    "LANE_THREADS",
    "MAX_SKIPPED_IN_A_ROW",
    "POLICY_DELAY",
    "Lanes",
    "Skips",
    "TD3Lane",
    "VAELane",
    "lane_generator",
    "make_lanes",
]

POLICY_DELAY = 2  # critic updates per actor (and target) update, as in TD3
# torch threads of each lane while a batch's VAE updates run beside its TD3 updates (vae.concurrent): one core each
LANE_THREADS = 1
MAX_SKIPPED_IN_A_ROW = 50  # non-finite updates in a row (VAE or TD3) before training stops with an error
LANE_SEEDS = {"vae": 1, "mirror": 2}  # added to the run's seed: the generator of each lane's own draws


def lane_generator(seed: int, lane: str) -> torch.Generator:
    """The generator of ``lane``'s own draws (``"vae"`` or ``"mirror"``) in a run seeded ``seed``."""
    return torch.Generator().manual_seed(seed + LANE_SEEDS[lane])


class Skips:
    """Skips an update whose loss or gradient is not finite (a step on it would turn the weights, or first the Adam
    moments, into NaN or inf), counts it (``counters.<part>_skipped``) and stops a run that keeps diverging."""

    def __init__(self, counters: Counters) -> None:
        self.counters = counters
        self.in_a_row = {"vae": 0, "td3": 0}

    def step(self, part: str, optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> bool:
        """Back-propagate ``loss`` and step ``optimizer`` if the loss and every gradient are finite; else clear the
        gradients. Whether it stepped."""
        optimizer.zero_grad()
        loss.backward()
        grads = [p.grad for group in optimizer.param_groups for p in group["params"] if p.grad is not None]
        # the largest |gradient|: NaN or inf exactly when a gradient holds one (a 2-norm can overflow finite ones)
        if not self.finite(part, loss, torch.nn.utils.get_total_norm(grads, norm_type=math.inf)):
            optimizer.zero_grad()
            return False
        optimizer.step()
        return True

    def finite(self, part: str, *values: torch.Tensor) -> bool:
        """Whether every value (a loss, a gradient norm) is finite; counts a skipped update."""
        if all(bool(torch.isfinite(v)) for v in values):
            self.in_a_row[part] = 0
            return True
        setattr(self.counters, f"{part}_skipped", getattr(self.counters, f"{part}_skipped") + 1)
        self.in_a_row[part] += 1
        if self.in_a_row[part] >= MAX_SKIPPED_IN_A_ROW:
            hint = "try a lower vae.lr or vae.beta" if part == "vae" else "check optim.* (learning rates, noise)"
            raise FloatingPointError(
                f"the {part.upper()} loss or its gradient was not finite for {MAX_SKIPPED_IN_A_ROW} updates in a "
                f"row (at {self.counters.frames} frames): the {part.upper()} diverged; {hint}"
            )
        return False


def repeat(timing: Timing, part: str, update: Callable[[], dict], times: int, stop) -> dict:
    """``update()`` up to ``times`` times (fewer once a stop is requested), timed as ``part``; the last losses."""
    losses: dict = {}
    with timing(part):
        for _ in range(times):
            if stop.requested:
                break
            losses.update(update())
    return losses


class TD3Lane:
    """One TD3 update per :meth:`update`: a buffer sample (``mirror`` of it mirrored), the critic's value loss, and
    every :data:`POLICY_DELAY`-th update the actor's loss and the target networks' soft update."""

    def __init__(
        self, loss, target, optimizers: dict, *, buffer, batch_size: int, entries: list, state_key: str,
        mirror: float, mirror_rng: torch.Generator, device: torch.device, counters: Counters, skips: Skips,
    ) -> None:  # fmt: skip
        self.loss, self.target, self.optimizers = loss, target, optimizers
        self.buffer, self.batch_size, self.entries, self.device = buffer, batch_size, entries, device
        self.state_key, self.mirror, self.mirror_rng = state_key, mirror, mirror_rng
        self.counters, self.skips = counters, skips

    def update(self) -> dict:
        sample = sample_entries(self.buffer, self.batch_size, self.entries)
        if self.mirror > 0:
            sample = mirror_share(sample, self.state_key, self.mirror, generator=self.mirror_rng)
        sample = sample.to(self.device)
        q_loss, _ = self.loss.value_loss(sample)
        out = {"loss_qvalue": q_loss.detach()}
        self.counters.td3_updates += 1
        if not self.skips.step("td3", self.optimizers["critic"], q_loss):
            return out
        if self.counters.td3_updates % POLICY_DELAY == 0:
            a_loss, _ = self.loss.actor_loss(sample)
            out["loss_actor"] = a_loss.detach()
            if self.skips.step("td3", self.optimizers["actor"], a_loss):
                self.target.step()
        return out


class VAELane:
    """The VAE trained from the same buffer (pixels -> depth): its warm-up (once, on the random frames, then a
    refresh of the buffer's states), the updates the frames earn until ``freeze_after`` updates, and
    :meth:`refresh`, which re-encodes the buffer's states with the current encoder."""

    def __init__(
        self, vae, loss, optimizer: torch.optim.Optimizer, *, buffer, batch_size: int, rng: torch.Generator,
        device: torch.device, train: bool, warmup_updates: int, freeze_after: int | None, spec, frames: int,
        counters: Counters, timing: Timing, skips: Skips, on_refresh: Callable[[], None],
    ) -> None:  # fmt: skip
        self.vae, self.loss, self.optimizer, self.rng = vae, loss, optimizer, rng
        self.buffer, self.batch_size, self.device = buffer, batch_size, device
        self.train, self.warmup_updates, self.freeze_after = train, warmup_updates, freeze_after
        self.spec, self.frames, self.on_refresh = spec, frames, on_refresh
        self.counters, self.timing, self.skips = counters, timing, skips

    def trainable(self) -> bool:
        return self.train and (self.freeze_after is None or self.counters.vae_updates < self.freeze_after)

    def update(self) -> dict:
        entries = [keys.PIXELS, keys.DEPTH]
        sample = sample_entries(self.buffer, self.batch_size, entries, generator=self.rng).to(self.device)
        # compute, not forward: forward enters TorchRL's process-wide exploration and recurrent modes, and the
        # TD3 updates on the other lane enter them at the same time (VAELoss.compute)
        out = self.loss.compute(sample)
        # a non-finite loss or gradient would turn every weight into NaN (and, through the latents, every action)
        self.skips.step("vae", self.optimizer, out["loss"])
        self.counters.vae_updates += 1
        return {f"vae_{k}": v.detach() for k, v in out.items()}

    def phase(self, earned: int, stop) -> dict:
        """The warm-up (once) and the updates ``earned`` by the new frames."""
        losses: dict = {}
        if not self.counters.vae_warm and self.train:
            with self.timing("vae"):
                for _ in range(self.warmup_updates):
                    losses.update(self.update())
            if self.warmup_updates:
                self.refresh()
            self.counters.vae_warm = True
        if self.trainable():
            losses.update(repeat(self.timing, "vae", self.update, earned, stop))
        return losses

    def refresh(self) -> None:
        with self.timing("refresh"):
            refresh_states(self.buffer, self.vae.encoder, self.spec, frames=self.frames)
        self.on_refresh()


class Lanes:
    """A batch's updates: the VAE lane's (``None`` for a model that reads pixels), then the TD3 lane's; with
    ``concurrent`` the VAE's on a second thread while the TD3's run on this one (each with :data:`LANE_THREADS`
    torch threads), once the VAE's warm-up is done (the TD3 updates wait for it: it ends with a refresh of the
    states they read); without a warm-up from the first batch on."""

    def __init__(self, td3: TD3Lane, vae: VAELane | None, *, timing: Timing, concurrent: bool) -> None:
        self.td3, self.vae, self.timing, self.concurrent = td3, vae, timing, concurrent
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None

    def vae_trainable(self) -> bool:
        return self.vae is not None and self.vae.trainable()

    def run(self, vae_earned: int, td3_earned: int, stop) -> dict:
        trainable = self.vae_trainable()
        warm = trainable and (self.vae.counters.vae_warm or not self.vae.warmup_updates)
        if not (self.concurrent and warm and vae_earned):
            losses = {**self._vae_phase(vae_earned, stop), **self._td3_phase(td3_earned, stop)}
        else:
            threads = torch.get_num_threads()
            torch.set_num_threads(LANE_THREADS)
            try:
                vae = self._lane().submit(self.vae.phase, vae_earned, stop)
                try:
                    td3 = self._td3_phase(td3_earned, stop)
                finally:
                    vae_losses = vae.result()  # the lane never outlives its batch: a checkpoint may follow
                losses = {**vae_losses, **td3}
            finally:
                torch.set_num_threads(threads)
        if trainable and not self.vae_trainable():  # just frozen: make the whole buffer consistent, once the
            self.vae.refresh()  # TD3 updates that read it are done
        return losses

    def _vae_phase(self, earned: int, stop) -> dict:
        return {} if self.vae is None else self.vae.phase(earned, stop)

    def _td3_phase(self, earned: int, stop) -> dict:
        return repeat(self.timing, "td3", self.td3.update, earned, stop)

    def _lane(self) -> concurrent.futures.ThreadPoolExecutor:
        if self._executor is None:
            self._executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="vae-updates")
        return self._executor

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None


def make_lanes(cfg, trainer) -> Lanes:
    """The lanes of a :class:`~torchrl_vaenav.training.td3.Trainer` (``cfg``: its ``TrainConfig``): the TD3 lane and
    (for the VAE models) the VAE lane, over its buffer, networks, optimisers, generators and counters."""
    t, skips = trainer, Skips(trainer.counters)
    td3 = TD3Lane(
        t.loss, t.target, t.optimizers, buffer=t.buffer, batch_size=cfg.replay_buffer.batch_size,
        entries=loss_keys(t.spec, n_steps=cfg.optim.n_steps, mirror=t.mirror), state_key=t.spec.state_key,
        mirror=cfg.optim.mirror, mirror_rng=t.mirror_rng, device=t.device, counters=t.counters, skips=skips,
    )  # fmt: skip
    vae = None
    if t.vae is not None:
        vae = VAELane(
            t.vae, t.vae_loss, t.optimizers["vae"], buffer=t.buffer, batch_size=cfg.vae.batch_size, rng=t.vae_rng,
            device=t.device, train=cfg.vae.train, warmup_updates=cfg.vae.warmup_updates,
            freeze_after=cfg.vae.freeze_after, spec=t.spec, frames=cfg.model.frames, counters=t.counters,
            timing=t.timing, skips=skips, on_refresh=t.checkpoints.wrote,
        )  # fmt: skip
    return Lanes(td3, vae, timing=t.timing, concurrent=cfg.vae.concurrent)
