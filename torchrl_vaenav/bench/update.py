"""The TD3 update alone, on a synthetic batch: no env, no collector, no VAE.

Times what ``Trainer`` does per TD3 update (``TD3Loss.value_loss``, the critics' Adam step, and every
``POLICY_DELAY``-th update ``TD3Loss.actor_loss``, the actor's Adam step and the target update), built by the
training code's own ``make_agent``, ``make_loss`` and ``make_optimizers`` from ``TrainConfig``'s defaults, and
its parts: the value loss forward and with its backward, the actor loss with its backward, the state front
(the stm/continuous LSTM) forward and with its backward, and the cost of one small op (a sigmoid on
``[128, 8]``, with and without autograd), which bounds what a network of many small ops can take.
"""

from __future__ import annotations

import statistics
import time

import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_vaenav import keys
from torchrl_vaenav.config import TrainConfig
from torchrl_vaenav.models import make_agent, model_spec, resolve_trunk
from torchrl_vaenav.models.factory import make_front
from torchrl_vaenav.training.buffer import STEPS, loss_keys
from torchrl_vaenav.training.lanes import POLICY_DELAY
from torchrl_vaenav.training.td3 import make_loss, make_optimizers

PIXELS_SHAPE = (3, 72, 178)


def _median_ms(fn, *, iters: int, repeats: int) -> float:
    """Median over ``repeats`` of the mean time of ``iters`` calls (ms), after ``iters`` warm-up calls."""
    for _ in range(iters):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(iters):
            fn()
        times.append((time.perf_counter() - t0) / iters)
    return 1e3 * statistics.median(times)


def synthetic_batch(model: str, batch: int, *, frames: int = 4, n_steps: int = 1) -> TensorDict:
    """A batch holding what ``TD3Loss`` reads for ``model`` (``loss_keys``), random values of the right shapes."""
    spec = model_spec(model)
    if spec.state_key == keys.PIXELS:
        state = lambda: torch.randint(0, 256, (batch, *PIXELS_SHAPE), dtype=torch.uint8)  # noqa: E731
    else:
        shape = (batch, spec.frames_of(frames), spec.feature_size()) if spec.stacked else (batch, spec.feature_size())
        state = lambda: torch.randn(shape)  # noqa: E731
    flag = lambda: torch.zeros(batch, 1, dtype=torch.bool)  # noqa: E731
    data = TensorDict(
        {
            spec.state_key: state(),
            keys.ACTION: torch.rand(batch, 2) * 2 - 1,
            "next": {spec.state_key: state(), "reward": torch.randn(batch, 1), "done": flag(), "terminated": flag()},
        },
        batch_size=[batch],
    )
    data["next", "truncated"] = flag()
    if n_steps > 1:
        data[STEPS] = torch.full((batch, 1), n_steps)
    missing = [k for k in loss_keys(spec, n_steps=n_steps) if k not in data.keys(True)]
    if missing:
        raise RuntimeError(f"the synthetic batch lacks {missing}: loss_keys changed, update synthetic_batch")
    return data


def run(
    *,
    model: str = "stm",
    batch: int = 128,
    threads: int = 1,
    iters: int = 40,
    repeats: int = 5,
    compile: bool = False,
    trunk: str | None = None,
) -> dict:
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = TrainConfig()
    cfg.model.name = model
    cfg.optim.compile = compile
    cfg.model.trunk = trunk
    action_spec = Bounded(-1.0, 1.0, shape=(2,))
    actor, qvalue = make_agent(model, action_spec, frames=cfg.model.frames, trunk=trunk)
    loss, target = make_loss(cfg, actor, qvalue, action_spec, torch.device("cpu"))
    optimizers = make_optimizers(cfg, loss, None)
    sample = synthetic_batch(model, batch, frames=cfg.model.frames, n_steps=cfg.optim.n_steps)
    count = [0]

    def step(optimizer, value):
        optimizer.zero_grad()
        value.backward()
        optimizer.step()

    def update():  # as TD3Lane.update, without its finiteness checks
        count[0] += 1
        step(optimizers["critic"], loss.value_loss(sample)[0])
        if count[0] % POLICY_DELAY == 0:
            step(optimizers["actor"], loss.actor_loss(sample)[0])
            target.step()

    def value_backward():
        loss.value_loss(sample)[0].backward()

    def actor_backward():
        loss.actor_loss(sample)[0].backward()

    def no_grad(fn):
        def wrapped():
            with torch.no_grad():
                fn()

        return wrapped

    t0 = time.perf_counter()
    for _ in range(POLICY_DELAY):  # the first updates compile (optim.compile): timed apart
        update()
    first = time.perf_counter() - t0
    timed = dict(iters=iters, repeats=repeats)
    times = {
        "ms_per_td3_update": _median_ms(update, **timed),
        "ms_value_loss_forward": _median_ms(no_grad(lambda: loss.value_loss(sample)), **timed),
        "ms_value_loss_with_backward": _median_ms(value_backward, **timed),
        "ms_actor_loss_with_backward": _median_ms(actor_backward, **timed),
    }
    front = make_front(model, frames=cfg.model.frames)
    state = sample[model_spec(model).state_key]
    if model_spec(model).front == "lstm":
        times["ms_lstm_front_forward"] = _median_ms(no_grad(lambda: front(state)), **timed)
        times["ms_lstm_front_with_backward"] = _median_ms(lambda: front(state).sum().backward(), **timed)
    small, tracked = torch.randn(batch, 8), torch.randn(batch, 8, requires_grad=True)
    times["us_per_small_op"] = 1e3 * _median_ms(lambda: torch.sigmoid(small), iters=1000, repeats=repeats)
    times["us_per_small_op_with_autograd"] = 1e3 * _median_ms(
        lambda: torch.sigmoid(tracked), iters=1000, repeats=repeats
    )
    return {
        "model": model,
        "batch_size": batch,
        "torch_threads": threads,
        "compile": compile,
        "trunk": resolve_trunk(model, trunk),
        "seconds_first_updates": round(first, 2),
        **{k: round(v, 3) for k, v in times.items()},
    }


def compare_trunks(*, batch: int = 32, threads: int = 2, pairs: int = 5) -> dict:
    """mobilenet's TD3 update with one shared MobileNetV2 (``model.trunk=shared``) against one per network
    (``separate``, the update before issue 43), both built in this process and timed in alternation, one update
    of each per pair (after ``POLICY_DELAY`` warm-up updates each): on a shared machine both see the same load.
    Each figure is the median of ``pairs`` timings of ``POLICY_DELAY`` updates (a critic-only update and one with
    the actor's step and the target update), per update."""
    torch.set_num_threads(threads)
    updates = {}
    for trunk in ("shared", "separate"):
        torch.manual_seed(0)
        cfg = TrainConfig()
        cfg.model.name, cfg.model.trunk = "mobilenet", trunk
        action_spec = Bounded(-1.0, 1.0, shape=(2,))
        actor, qvalue = make_agent("mobilenet", action_spec, trunk=trunk)
        loss, target = make_loss(cfg, actor, qvalue, action_spec, torch.device("cpu"))
        updates[trunk] = _update_fn(loss, target, make_optimizers(cfg, loss, None), synthetic_batch("mobilenet", batch))
    times: dict[str, list[float]] = {trunk: [] for trunk in updates}
    for fn in updates.values():
        for _ in range(POLICY_DELAY):
            fn()
    for _ in range(pairs):
        for trunk, fn in updates.items():
            t0 = time.perf_counter()
            for _ in range(POLICY_DELAY):
                fn()
            times[trunk].append(1e3 * (time.perf_counter() - t0) / POLICY_DELAY)
    median = {trunk: round(statistics.median(ts), 1) for trunk, ts in times.items()}
    return {
        "model": "mobilenet",
        "batch_size": batch,
        "torch_threads": threads,
        "pairs": pairs,
        "ms_per_td3_update": median,
        "runs_ms": {trunk: [round(t, 1) for t in ts] for trunk, ts in times.items()},
        "separate_over_shared": round(median["separate"] / median["shared"], 2),
    }


def _update_fn(loss, target, optimizers, sample):
    """One TD3 update as ``TD3Lane.update`` makes it (without its finiteness checks), counting its calls."""
    count = [0]

    def step(optimizer, value):
        optimizer.zero_grad()
        value.backward()
        optimizer.step()

    def update():
        count[0] += 1
        step(optimizers["critic"], loss.value_loss(sample)[0])
        if count[0] % POLICY_DELAY == 0:
            step(optimizers["actor"], loss.actor_loss(sample)[0])
            target.step()

    return update
