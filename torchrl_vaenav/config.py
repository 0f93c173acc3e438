"""Typed, grouped training configuration. Only factories and the training function read it.

Hydra (``recipes/train.py``) fills these dataclasses from ``recipes/config``; Python code can build
them directly. :func:`validate` rejects impossible values with a message naming the field.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from torchrl_vaenav.config_checks import MAX_SEED as MAX_SEED
from torchrl_vaenav.config_checks import choice as _choice
from torchrl_vaenav.config_checks import flag as _flag
from torchrl_vaenav.config_checks import optional_positive as _optional_positive
from torchrl_vaenav.config_checks import positive as _positive
from torchrl_vaenav.config_checks import seed as _seed
from torchrl_vaenav.config_checks import text as _text
from torchrl_vaenav.models.factory import MODELS, resolve_trunk
from torchrl_vaenav.plan_config import TEST_SEED as TEST_SEED
from torchrl_vaenav.plan_config import PlanConfig, check_eval_layouts, check_split, validate_plan
from torchrl_vaenav.plan_config import corridor_of as corridor_of
from torchrl_vaenav.sim.config import FINISHES, SimConfig
from torchrl_vaenav.sim.layouts import DRAWN_LAYOUTS, parse_order

EXPLORATIONS = ("gaussian", "ou")
BACKENDS = ("local", "ray")  # collector.backend
ENCODES = ("main", "worker")  # collector.encode
LOGGER_BACKENDS = ("wandb", "csv")
LOGGER_MODES = ("offline", "online", "disabled")
MAX_START_JITTER = 1.0  # m, as SimConfig allows
FAR = SimConfig.far  # m, the camera's far plane (not configurable from TrainConfig)


@dataclass
class EnvConfig:
    """The corridor (any :class:`~torchrl_vaenav.sim.SimConfig` field of the same name)."""

    # train, rearranged, random, or an explicit order: distinct obstacle ids in 1..9 joined by dashes,
    # e.g. env.layout=7-5-8-9-2-1-6-4-3 on the command line (a single id such as 3 flies one obstacle)
    layout: str = "train"
    control_hz: float = 5.0  # control steps per second (Hz), > 0
    imu_noise: float = 0.0  # scale of the IMU noise (SimConfig.imu_noise), >= 0; 0 disables it
    start_jitter: float = 0.3  # m, half-range of the uniform start offset in y and z, in [0, 1]
    max_steps: int | None = None  # step cap per flight (> 0), or null: the corridor's steps plus 10%
    # share of *training* flights (in [0, 1]) that start in the gap before a random obstacle slot instead of at
    # the start line; test flights always start at the start line. 0 is the paper's single starting point
    start_spread: float = 0.0
    # relative weights of the slots a spread start picks, one per slot 2..9 (the gap before O2, ..., before the
    # last obstacle), e.g. env.start_weights=[1,2,3,4,5,6,7,8]; null picks them uniformly. Needs start_spread > 0
    start_weights: list[float] | None = None
    # relative weights of the *obstacles* a spread start is placed before, one per obstacle O1..O9 wherever the
    # layout puts it (on a random corridor O9 stands in any slot), e.g. env.start_obstacle_weights=[1,1,1,1,1,1,1,3,3];
    # an obstacle in the first slot has the start line before it. null: start_weights decides. Not with start_weights
    start_obstacle_weights: list[float] | None = None
    # reaching the finish: terminal (the paper) or truncate (TD targets bootstrap beyond the finish; the end
    # wall moves out of the camera's range), for training and test flights alike
    finish: str = "terminal"
    # with a layout drawn at every reset (random or shuffled): the share of *training* resets (in [0, 1]) that fly
    # the train corridor instead of a new draw; test flights fly their own layout. 0: every reset draws
    train_share: float = 0.0
    # with layout random: the share of *training* resets (in [0, 1]) that fly a shuffled corridor (the train
    # corridor's obstacles in a new order) instead of a new random one; train_share + shuffled_share <= 1
    shuffled_share: float = 0.0
    # a curriculum of the *training* resets' corridors: stages [until_frames, train_share, shuffled_share] with
    # increasing until_frames; until a stage's frames the resets mix with its shares,
    # after the last stage with train_share / shuffled_share above. E.g. with layout random,
    # env.curriculum=[[10000,1,0],[20000,0.5,0.5]]: the train corridor, then it and shuffled ones, then the mix
    # configured above. null: that mix throughout. Needs the envs in the main process (backend=local, encode=main)
    curriculum: list[Any] | None = None  # stages of three numbers each (validated here, not by the schema)


@dataclass
class ModelConfig:
    """Which of the four models, and its state construction."""

    name: str = "stm"
    frames: int = 4
    # mobilenet: one MobileNetV2 shared by actor and critics ("shared", SharedTrunkTD3Loss) or one per network
    # ("separate"); null is the model's default (shared for mobilenet, separate for the latent models)
    trunk: str | None = None


@dataclass
class VAEConfig:
    """The VAE trained beside TD3 (ignored by ``mobilenet``)."""

    beta: float = 1.0
    lr: float = 1e-3
    batch_size: int = 32
    update_every: int = 10  # env frames between two VAE updates
    warmup_updates: int = 400  # VAE updates on the random initial frames before TD3 starts
    freeze_after: int | None = None  # stop training the VAE after this many updates
    refresh_every: int | None = None  # re-encode the buffer's states with the current encoder every N frames
    # reconstruct the depth clipped at this range (m, at most the camera's 10 m far plane; VAELoss's depth_range):
    # a latent of what is near. null reconstructs the whole depth map
    depth_range: float | None = None
    # run a batch's VAE updates on a second thread while its TD3 updates run (one torch thread each): the same
    # updates, from the same buffer, overlapped on two cores (the VAE draws from a generator of its own)
    concurrent: bool = True
    # start from a VAE saved by recipes/fit_vae.py (e.g. fitted on frames from poses spread over the corridor)
    # instead of a fresh one: a path, or null
    init: str | None = None
    # false: never update the VAE (no warm-up, no updates, no stale latents); needs vae.init
    train: bool = True


@dataclass
class CollectorConfig:
    total_frames: int = 40_000
    frames_per_batch: int = 200
    init_random_frames: int = 3_000
    exploration: str = "gaussian"
    exploration_scale: float = 0.2
    # the noise decays linearly from exploration_scale to this over total_frames (TorchRL's annealing); null keeps
    # it constant. Needs the policy in the main process (backend=local, encode=main)
    exploration_final_scale: float | None = None
    num_workers: int = 1  # envs collecting at once (frames_per_batch is split between them)
    backend: str = "local"  # local: TorchRL batched env in this process's collector; ray: RayCollector
    encode: str = "main"  # local backend: VAE encode in the main process (main) or in each worker (worker)


@dataclass
class ReplayBufferConfig:
    capacity: int = 50_000
    batch_size: int = 128
    # dump the buffer beside each latest.pt (replay_buffer-<frames>-<id>/, the filled part: up to ~64 KB a
    # transition) so that a resumed run continues with it instead of refilling it; false: neither written nor read
    checkpoint: bool = True
    # once the run finishes, keep the last dump (the one latest.pt names) so that it can be extended with its
    # buffer (raise collector.total_frames, resume=true); false: a finished run deletes its dumps. While a run
    # trains (or after it was interrupted) one dump is kept either way
    keep_last_dump: bool = False


@dataclass
class OptimConfig:
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    utd_ratio: float = 1.0  # TD3 updates per env frame
    policy_noise: float = 0.2  # std of TD3's target-policy smoothing noise (action units), finite, >= 0
    noise_clip: float = 0.5  # that noise is clipped to +-noise_clip, finite, >= 0
    # n-step TD targets (TorchRL's MultiStep on each collector batch; 3 in DrQ-v2); 1 is TD3's one-step target
    n_steps: int = 1
    # run TD3Loss's two losses as compiled tensor functions (CompiledTD3Loss; single, continuous and stm; needs a
    # C++ compiler, and the first updates wait for the compilation): same losses and gradients, less dispatch
    compile: bool = False
    # the actor's and critics' learning rates decay linearly from actor_lr / critic_lr to this share of them over
    # collector.total_frames (re-applied on resume); null keeps them constant. Late updates move the policy less
    lr_final_scale: float | None = None
    # share of each TD3 batch replaced by its mirror image (y -> -y: the frames flipped left-right and encoded, the
    # lateral IMU values and vy negated; torchrl_vaenav.transforms.mirror), in [0, 1]; 0 trains on the flights as
    # flown. The training env then also builds state_mirror (one more VAE encode per frame), which the buffer keeps
    mirror: float = 0.0


@dataclass
class LoggerConfig:
    backend: str = "wandb"  # wandb (offline) or csv
    project: str = "torchrl_vaenav"  # a non-empty string
    mode: str = "offline"
    group: str | None = None  # a non-empty string, or null


@dataclass
class EvalConfig:
    every_frames: int = 5_000
    flights: int = 10
    seed: int = 10_000  # test flights use seeds seed, seed + 1, ... (a non-negative integer)
    final_flights: int = 100  # test flights per corridor of the plan (plan.flights may give a corridor others)
    final_workers: int = 1  # processes flying the plan's test corridors at once (one torch thread each): same flights
    # the validation corridors: the periodic evaluation flies each `flights` times, best.pt chosen on their mean.
    # train, shuffled and random (a new corridor per flight, drawn from the flight's seed), fixed corridors
    # (random-<N>, shuffled-<N>, an order such as 7-5-8) or a range (random-3001..3020: twenty corridors); null: the
    # training layout. Never the rearranged corridor nor one of plan.corridors (test corridors; train excepted)
    layouts: list[str] | None = None
    # how best.pt is chosen from the periodic evaluations (SELECT_RULES): eq2, Eq. 2 (1e-3 x the distance, m, breaks
    # ties); finish, the finish share (then Eq. 2, then the distance). A resume keeps the rule its run was chosen by
    select: str = "eq2"
    video: bool = False  # after the final evaluation: one test flight as <out>/eval/flight.gif, logged as a video


@dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    vae: VAEConfig = field(default_factory=VAEConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    replay_buffer: ReplayBufferConfig = field(default_factory=ReplayBufferConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    seed: int = 0  # a non-negative integer
    output_dir: str = "runs/default"  # a non-empty path
    resume: bool = False
    checkpoint_every: int = 5_000  # env frames
    progress: bool = True
    device: str = "auto"  # where the networks and updates run: auto (cuda when available), cpu, cuda, cuda:N

    def to_dict(self) -> dict:
        return asdict(self)


# The keys of TrainConfig (a section: all its keys) that change how a run is named, logged, evaluated or computed,
# not what it learns: the report leaves them out of a run's departures from the paper's method. True: runs that
# differ only in it are one run (a resumed sweep finds its folders again whatever it sets), so a multirun job's
# folder name leaves it out too (recipes/config/train.yaml's exclude_keys, through the vaenav_unnamed_keys resolver
# of recipes/train.py); False: a sweep over it gives a folder per value (speed levers compared side by side).
NOT_LEARNING = {
    "seed": True,  # in the run's name
    "output_dir": True,
    "resume": True,
    "progress": True,
    "device": True,
    "logger.group": True,
    "logger.mode": True,
    "logger.backend": False,
    "logger.project": False,
    "checkpoint_every": False,
    "plan": False,  # the test flights and the bars: chosen by `recipe=...`, they change no training
    "eval.final_flights": False,  # the test flights replace the run's final evaluation
    "eval.final_workers": True,  # how many processes fly the test flights (the same flights)
    "optim.compile": False,  # the same losses compiled (CompiledTD3Loss): same arithmetic
    "collector.num_workers": False,  # how collection is spread over processes
    "collector.encode": False,  # where the VAE encodes (main process or worker)
    "replay_buffer.keep_last_dump": False,  # whether the buffer's last dump is kept after the run's end
}


SELECT_RULES = ("eq2", "finish")  # eval.select: see selection_score


def selection_score(summary: dict, rule: str) -> float:
    """The score by which ``eval.select``'s ``rule`` ranks a periodic evaluation's summary (best.pt: the highest).
    ``eq2``: Eq. 2 + 1e-3 x the distance (m). ``finish``: the finish share + 1e-4 x Eq. 2 + 1e-7 x the distance, so a
    higher finish share wins whatever the rest (the share moves in steps of 1/flights, Eq. 2 and the distance add
    under 1.1e-4: up to 9,000 flights per evaluation), Eq. 2 breaks ties, then the distance."""
    eq2, distance = summary["average_avoidance_rate"], summary["average_distance_m"]
    if rule == "eq2":
        return eq2 + 1e-3 * distance
    if rule == "finish":
        return summary["success_rate"] + 1e-4 * eq2 + 1e-7 * distance
    raise ValueError(f"eval.select must be one of {list(SELECT_RULES)}, got {rule!r}")


# eval keys a resume may not change although RESUMABLE holds their section: best.pt's score is compared with the
# checkpoint's best under the rule it was chosen by
NOT_RESUMABLE = ("eval.select",)

# What a resumed run may change beside the keys of NOT_LEARNING: its budget (to extend it), the periodic evaluation
# and the test plan (they change no training), whether the buffer is dumped and its last dump kept, and vae.init (a
# resumed run's VAE comes from its checkpoint; the path differs between checkouts)
RESUMABLE = (
    "collector.total_frames",
    "eval",
    "plan",
    "replay_buffer.checkpoint",
    "replay_buffer.keep_last_dump",
    "vae.init",
)


def resume_changes(saved: dict, cfg: TrainConfig) -> list[str]:
    """``"<key>: <saved> -> <now>"`` for each key whose value in a checkpoint's saved configuration (``saved``:
    :meth:`TrainConfig.to_dict` of the run) differs from ``cfg``'s and that a resume may not change (all but
    :data:`NOT_LEARNING` and :data:`RESUMABLE`; :data:`NOT_RESUMABLE` counts). A key the saved configuration lacks (a
    run of an older version) counts with its default."""
    now, before, defaults = _flat(cfg.to_dict()), _flat(saved), _flat(TrainConfig().to_dict())
    changes = []
    for key, value in now.items():
        resumable = key not in NOT_RESUMABLE and any(key == k or key.startswith(k + ".") for k in RESUMABLE)
        if not_learning(key) or resumable:
            continue
        old = before.get(key, defaults.get(key))
        if _plain(old) != _plain(value):
            changes.append(f"{key}: {old!r} -> {value!r}")
    return changes


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _plain(value):
    """Lists and tuples alike (a checkpoint's JSON-like config holds lists)."""
    return [_plain(v) for v in value] if isinstance(value, list | tuple) else value


def not_learning(key: str) -> bool:
    """Whether ``key`` (``optim.compile``, ``plan.bars``, ``logger``) is, or lies under, a key of :data:`NOT_LEARNING`;
    a section counts when all its keys do."""
    if any(key == k or key.startswith(k + ".") for k in NOT_LEARNING):
        return True
    under = [k for k in NOT_LEARNING if k.startswith(key + ".")]
    fields = getattr(TrainConfig(), key, None)
    return bool(under) and hasattr(fields, "__dataclass_fields__") and len(under) == len(fields.__dataclass_fields__)


def error_line(err: BaseException) -> str:
    """An error as one line for a recipe's stderr: omegaconf errors as ``<full_key>: <message>``, any
    other message with its line breaks folded into ``; ``."""
    full_key, msg = getattr(err, "full_key", None), getattr(err, "msg", None)
    text = f"{full_key}: {msg}" if full_key and msg else str(err)
    return "; ".join(line.strip() for line in text.splitlines() if line.strip()) or type(err).__name__


def resolve_device(name: str) -> torch.device:
    """``auto`` -> ``cuda`` when torch sees a GPU, else ``cpu``; ``cpu``, ``cuda`` and ``cuda:N`` as given."""
    if not isinstance(name, str) or not re.fullmatch(r"auto|cpu|cuda(:\d+)?", name):
        raise ValueError(f"device: unknown {name!r}; accepted: 'auto', 'cpu', 'cuda', 'cuda:N'")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device={name!r}, but torch sees no CUDA device here; use device=cpu or device=auto")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(f"device={name!r}, but torch sees {torch.cuda.device_count()} CUDA device(s)")
    return device


def validate(cfg: TrainConfig, *, check_files: bool = True) -> TrainConfig:
    """Check every field up front; raise ``ValueError`` naming the field and what is accepted.

    Nothing is coerced: a value that passes is used exactly as given. ``check_files=False`` skips the check that
    ``vae.init`` names a file (a loaded checkpoint carries its VAE's weights, wherever it was trained).
    """
    _validate_env(cfg.env)
    if not isinstance(cfg.model.name, str) or cfg.model.name not in MODELS:
        raise ValueError(f"model.name: unknown model {cfg.model.name!r}; accepted: {list(MODELS)}")
    _positive("model.frames", cfg.model.frames, integer=True)
    resolve_trunk(cfg.model.name, cfg.model.trunk)  # raises for an unknown trunk or "shared" on a latent model
    _validate_vae(cfg.vae, check_files=check_files)
    _validate_collector(cfg.collector)
    if cfg.env.curriculum is not None:
        if cfg.collector.backend != "local" or cfg.collector.encode != "main":
            raise ValueError(
                "env.curriculum changes the mix of the training envs' resets from the main process: it needs "
                f"collector.backend=local and collector.encode=main, got {cfg.collector.backend} and "
                f"{cfg.collector.encode}"
            )
    _positive("replay_buffer.capacity", cfg.replay_buffer.capacity, integer=True)
    _positive("replay_buffer.batch_size", cfg.replay_buffer.batch_size, integer=True)
    _flag("replay_buffer.checkpoint", cfg.replay_buffer.checkpoint)
    _flag("replay_buffer.keep_last_dump", cfg.replay_buffer.keep_last_dump)
    if cfg.replay_buffer.batch_size > cfg.replay_buffer.capacity:
        raise ValueError(
            f"replay_buffer.batch_size ({cfg.replay_buffer.batch_size}) is larger than replay_buffer.capacity "
            f"({cfg.replay_buffer.capacity})"
        )
    if cfg.vae.batch_size > cfg.replay_buffer.capacity:
        raise ValueError(f"vae.batch_size ({cfg.vae.batch_size}) is larger than replay_buffer.capacity")
    _validate_optim(cfg.optim)
    if cfg.optim.mirror > 0 and not MODELS[cfg.model.name].uses_vae:
        raise ValueError(
            f"optim.mirror mirrors the VAE's latent state of single, continuous and stm; model.name is "
            f"{cfg.model.name!r}: set optim.mirror=0"
        )
    if cfg.optim.mirror > 0 and cfg.vae.refresh_every is not None:
        raise ValueError(
            "optim.mirror keeps mirrored states that vae.refresh_every would not re-encode: set vae.refresh_every=null "
            "or optim.mirror=0"
        )
    if cfg.optim.compile and MODELS[cfg.model.name].front not in ("identity", "lstm"):
        raise ValueError(
            f"optim.compile=true runs the losses of the latent models (single, continuous, stm); model.name is "
            f"{cfg.model.name!r}: set optim.compile=false"
        )
    _choice("logger.backend", cfg.logger.backend, LOGGER_BACKENDS)
    _text("logger.project", cfg.logger.project)
    _choice("logger.mode", cfg.logger.mode, LOGGER_MODES)
    _text("logger.group", cfg.logger.group, optional=True)
    _positive("eval.every_frames", cfg.eval.every_frames, integer=True)
    _positive("eval.flights", cfg.eval.flights, integer=True)
    _seed("eval.seed", cfg.eval.seed)
    _positive("eval.final_flights", cfg.eval.final_flights, integer=True, allow_zero=True)
    _positive("eval.final_workers", cfg.eval.final_workers, integer=True)
    check_eval_layouts(cfg.eval.layouts)
    if cfg.eval.select not in SELECT_RULES:
        raise ValueError(
            f"eval.select must be one of {list(SELECT_RULES)} (how best.pt is chosen from the periodic evaluations), "
            f"got {cfg.eval.select!r}"
        )
    _flag("eval.video", cfg.eval.video)
    if cfg.eval.video and not cfg.eval.final_flights:
        raise ValueError("eval.video=true records a flight after the final evaluation; it needs eval.final_flights > 0")
    validate_plan(cfg.plan)
    check_split(cfg.eval.layouts, cfg.plan)
    if cfg.plan.checkpoint == "best" and cfg.eval.final_flights and cfg.eval.every_frames > cfg.collector.total_frames:
        raise ValueError(
            f"plan.checkpoint=best flies best.pt, which the periodic evaluation chooses; eval.every_frames "
            f"({cfg.eval.every_frames}) is above collector.total_frames ({cfg.collector.total_frames}), so none runs"
        )
    _seed("seed", cfg.seed)
    _text("output_dir", cfg.output_dir)
    _flag("resume", cfg.resume)
    _positive("checkpoint_every", cfg.checkpoint_every, integer=True)
    _flag("progress", cfg.progress)
    device = resolve_device(cfg.device)
    workers_run_policy = cfg.collector.backend == "ray" or cfg.collector.encode == "worker"
    if device.type != "cpu" and cfg.collector.num_workers > 1 and workers_run_policy:
        raise ValueError(
            f"device={cfg.device!r} ({device}) runs the policy in the main process: collector workers that run "
            "the policy themselves (collector.encode=worker, collector.backend=ray) are CPU-only; "
            "use collector.encode=main"
        )
    return cfg


def _validate_env(env: EnvConfig) -> None:
    if not isinstance(env.layout, str):
        raise ValueError(
            f"env.layout must be a string (a layout name or dash-separated ids such as '7-5-8'), got {env.layout!r}"
        )
    try:
        parse_order(env.layout)
    except ValueError as err:
        raise ValueError(f"env.layout: {err}") from None
    _positive("env.control_hz", env.control_hz)
    _positive("env.imu_noise", env.imu_noise, allow_zero=True)
    _positive("env.start_jitter", env.start_jitter, allow_zero=True)
    if env.start_jitter > MAX_START_JITTER:
        raise ValueError(f"env.start_jitter must be at most {MAX_START_JITTER} m, got {env.start_jitter!r}")
    _optional_positive("env.max_steps", env.max_steps)
    _positive("env.start_spread", env.start_spread, allow_zero=True)
    if env.start_spread > 1:
        raise ValueError(f"env.start_spread must be a share in [0, 1], got {env.start_spread!r}")
    if env.start_weights is not None:
        if not isinstance(env.start_weights, list | tuple):
            raise ValueError(
                f"env.start_weights must be null or a list of weights, one per obstacle slot 2..9 (e.g. "
                f"[1,2,3,4,5,6,7,8]), got {env.start_weights!r}"
            )
        try:  # the simulator's own check: the layout's number of slots, the values, start_spread > 0
            SimConfig(layout=env.layout, start_spread=env.start_spread, start_weights=tuple(env.start_weights))
        except ValueError as err:
            raise ValueError(f"env.start_weights: {err}") from None
    if env.start_obstacle_weights is not None:
        if not isinstance(env.start_obstacle_weights, list | tuple):
            raise ValueError(
                f"env.start_obstacle_weights must be null or a list of weights, one per obstacle O1..O9 (e.g. "
                f"[1,1,1,1,1,1,1,3,3]), got {env.start_obstacle_weights!r}"
            )
        try:  # the simulator's own check: nine values, not beside start_weights, start_spread > 0
            SimConfig(
                layout=env.layout,
                start_spread=env.start_spread,
                start_weights=None if env.start_weights is None else tuple(env.start_weights),
                start_obstacle_weights=tuple(env.start_obstacle_weights),
            )
        except ValueError as err:
            raise ValueError(f"env.start_obstacle_weights: {err}") from None
    _choice("env.finish", env.finish, FINISHES)
    _validate_mix(env)
    if env.curriculum is not None:
        _validate_curriculum(env)


def _validate_mix(env: EnvConfig) -> None:
    """The training resets' mix: ``train_share`` and ``shuffled_share`` with a layout they can draw from."""
    _positive("env.train_share", env.train_share, allow_zero=True)
    if env.train_share > 1:
        raise ValueError(f"env.train_share must be a share in [0, 1], got {env.train_share!r}")
    if env.train_share > 0 and env.layout not in DRAWN_LAYOUTS:
        raise ValueError(
            f"env.train_share={env.train_share!r} mixes the train corridor into a layout drawn at every reset; "
            f"env.layout must be one of {list(DRAWN_LAYOUTS)}, got {env.layout!r}"
        )
    _positive("env.shuffled_share", env.shuffled_share, allow_zero=True)
    if env.shuffled_share > 1:
        raise ValueError(f"env.shuffled_share must be a share in [0, 1], got {env.shuffled_share!r}")
    if env.shuffled_share > 0 and env.layout != "random":
        raise ValueError(
            f"env.shuffled_share={env.shuffled_share!r} mixes shuffled corridors into random ones; env.layout "
            f"must be 'random', got {env.layout!r}"
        )
    if env.train_share + env.shuffled_share > 1:
        raise ValueError(
            f"env.train_share + env.shuffled_share must be at most 1 (shares of the training resets), got "
            f"{env.train_share!r} + {env.shuffled_share!r}"
        )


def _validate_curriculum(env: EnvConfig) -> None:
    """Each stage ``[until_frames, train_share, shuffled_share]``: frames increasing, shares as the base ones."""
    accepted = "a list of stages [until_frames, train_share, shuffled_share], e.g. [[10000,1,0],[20000,0.5,0.5]]"
    if not isinstance(env.curriculum, list | tuple) or not env.curriculum:
        raise ValueError(f"env.curriculum must be null or {accepted}; got {env.curriculum!r}")
    before = 0
    for i, stage in enumerate(env.curriculum):
        if not isinstance(stage, list | tuple) or len(stage) != 3:
            raise ValueError(f"env.curriculum[{i}] must be [until_frames, train_share, shuffled_share]; got {stage!r}")
        until, train, shuffled = stage
        if isinstance(until, float) and until.is_integer():
            until = int(until)  # a YAML list of numbers reads 10000 as 10000.0 under list[list[float]]
        _positive(f"env.curriculum[{i}] until_frames", until, integer=True)
        if until <= before:
            raise ValueError(
                f"env.curriculum's until_frames must increase from stage to stage; stage {i} has {until} after {before}"
            )
        before = until
        try:  # the mix's own checks: shares in [0, 1], at most 1 together, a layout each share can draw from
            _validate_mix(replace(env, train_share=train, shuffled_share=shuffled, curriculum=None))
        except ValueError as err:
            raise ValueError(f"env.curriculum[{i}] (stage until {until} frames): {err}") from None


def layout_mix(env: EnvConfig, frames: int) -> tuple[float, float]:
    """``(train_share, shuffled_share)`` of the training resets after ``frames`` env frames: those of the first
    ``env.curriculum`` stage whose ``until_frames`` is above ``frames``, else ``env.train_share`` and
    ``env.shuffled_share``."""
    for until, train, shuffled in env.curriculum or ():
        if frames < until:
            return float(train), float(shuffled)
    return env.train_share, env.shuffled_share


def _validate_vae(vae: VAEConfig, *, check_files: bool = True) -> None:
    for name in ("beta", "lr"):
        _positive(f"vae.{name}", getattr(vae, name))
    for name in ("batch_size", "update_every"):
        _positive(f"vae.{name}", getattr(vae, name), integer=True)
    _positive("vae.warmup_updates", vae.warmup_updates, integer=True, allow_zero=True)
    for name in ("freeze_after", "refresh_every"):
        _optional_positive(f"vae.{name}", getattr(vae, name))
    if vae.depth_range is not None:
        _positive("vae.depth_range", vae.depth_range)
        if vae.depth_range > FAR:
            raise ValueError(
                f"vae.depth_range must be at most the camera's far plane, {FAR} m, got {vae.depth_range!r}"
            )
    _flag("vae.concurrent", vae.concurrent)
    _text("vae.init", vae.init, optional=True)
    if check_files and vae.init is not None and not Path(vae.init).is_file():
        raise ValueError(f"vae.init: no file at {vae.init!r}; give a VAE saved by recipes/fit_vae.py (vae.pt) or null")
    _flag("vae.train", vae.train)
    if not vae.train and vae.init is None:
        raise ValueError("vae.train=false freezes the VAE from the start: give the VAE to freeze with vae.init")


def _validate_collector(col: CollectorConfig) -> None:
    for name in ("total_frames", "frames_per_batch", "num_workers"):
        _positive(f"collector.{name}", getattr(col, name), integer=True)
    if col.frames_per_batch % col.num_workers:
        raise ValueError(
            f"collector.frames_per_batch ({col.frames_per_batch}) must be a multiple of "
            f"collector.num_workers ({col.num_workers})"
        )
    _choice("collector.backend", col.backend, BACKENDS)
    _choice("collector.encode", col.encode, ENCODES)
    _positive("collector.init_random_frames", col.init_random_frames, integer=True, allow_zero=True)
    _positive("collector.exploration_scale", col.exploration_scale, allow_zero=True)
    _choice("collector.exploration", col.exploration, EXPLORATIONS)
    final = col.exploration_final_scale
    if final is not None:
        _positive("collector.exploration_final_scale", final, allow_zero=True)
        if final > col.exploration_scale:
            raise ValueError(
                f"collector.exploration_final_scale ({final!r}) must be at most collector.exploration_scale "
                f"({col.exploration_scale!r}): the noise decays"
            )
        if col.backend != "local" or col.encode != "main":
            raise ValueError(
                "collector.exploration_final_scale anneals the policy of the main process: it needs "
                "collector.backend=local and collector.encode=main"
            )


def _validate_optim(optim: OptimConfig) -> None:
    for name in ("actor_lr", "critic_lr", "tau", "utd_ratio", "gamma"):
        _positive(f"optim.{name}", getattr(optim, name))
    if not optim.gamma < 1:
        raise ValueError(f"optim.gamma must lie in (0, 1), got {optim.gamma!r}")
    if optim.tau > 1:
        raise ValueError(f"optim.tau must be at most 1, got {optim.tau!r}")
    _positive("optim.n_steps", optim.n_steps, integer=True)
    _flag("optim.compile", optim.compile)
    for name in ("policy_noise", "noise_clip"):  # TD3's target policy smoothing (std, clip), action units
        _positive(f"optim.{name}", getattr(optim, name), allow_zero=True)
    _positive("optim.mirror", optim.mirror, allow_zero=True)
    if optim.mirror > 1:
        raise ValueError(f"optim.mirror must be a share in [0, 1] of each TD3 batch, got {optim.mirror!r}")
    if optim.lr_final_scale is not None:
        _positive("optim.lr_final_scale", optim.lr_final_scale, allow_zero=True)
        if optim.lr_final_scale > 1:
            raise ValueError(
                f"optim.lr_final_scale must be a share in [0, 1] of the learning rates (they decay), got "
                f"{optim.lr_final_scale!r}; null keeps them constant"
            )
