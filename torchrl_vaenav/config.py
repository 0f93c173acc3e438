"""Typed, grouped training configuration. Only factories and the training function read it.

Hydra (``recipes/train.py``) fills these dataclasses from ``recipes/config``; Python code can build
them directly. :func:`validate` rejects impossible values with a message naming the field.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from torchrl_vaenav.models.factory import MODELS, resolve_trunk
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
    # reaching the finish: terminal (the paper) or truncate (TD targets bootstrap beyond the finish; the end
    # wall moves out of the camera's range), for training and test flights alike
    finish: str = "terminal"
    # with a layout drawn at every reset (random or shuffled): the share of *training* resets (in [0, 1]) that fly
    # the train corridor instead of a new draw; test flights fly their own layout. 0: every reset draws
    train_share: float = 0.0
    # with layout random: the share of *training* resets (in [0, 1]) that fly a shuffled corridor (the train
    # corridor's obstacles in a new order) instead of a new random one; train_share + shuffled_share <= 1
    shuffled_share: float = 0.0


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
    final_flights: int = 100
    # the corridors the periodic evaluation flies, `flights` each, best.pt chosen on their mean: train, shuffled
    # and random (shuffled and random: a new corridor per flight, drawn from the flight's seed); null: the
    # training layout. The rearranged corridor is a test corridor, never a selection one
    layouts: list[str] | None = None
    video: bool = False  # after the final evaluation: one test flight as <out>/eval/flight.gif, logged as a video


PLAN_CHECKPOINTS = ("latest", "best")  # plan.checkpoint: latest.pt (the run's end) or best.pt (chosen on eval.layouts)
BAR_FAMILIES = ("train", "rearranged", "random")  # plan.bars: the corridors a bar holds on (random: random-<N> pooled)
BAR_METRICS = ("finish", "eq2", "distance")  # finish share, Equation 2, mean distance (m)
TEST_SEED = 20_000  # the first test flight's seed: test flights never share a seed with the periodic evaluation


@dataclass
class PlanConfig:
    """How a recipe's runs are judged: the test corridors flown after training, the checkpoint the figures read, and
    the bars. A recipe (``recipes/config/recipe/<name>.yaml``) declares it before its runs start; the run's
    ``config.json`` records it, and the report reads the bars from there. The test corridors choose nothing:
    ``best.pt`` is chosen on the periodic evaluation's corridors (``eval.layouts``, seeds ``eval.seed`` ...)."""

    recipe: str = "paper"  # the recipe's name (recipes/config/recipe/<name>.yaml); `paper` is TrainConfig's defaults
    # which checkpoint the test flights fly and the figures read: latest (latest.pt, into <run>/eval/) or best
    # (best.pt, into <run>/eval_best/)
    checkpoint: str = "latest"
    # the test corridors, eval.final_flights flights each from seeds `seed`, `seed + 1`, ...: train, rearranged, an
    # explicit order such as 7-5-8, or random-<N> (the fixed random corridor drawn from seed N, held out from training)
    corridors: list[str] = field(default_factory=lambda: ["train", "rearranged"])
    seed: int = TEST_SEED  # the first test flight's seed (start jitter), a non-negative integer
    # the bars, each "<family>.<metric> >= <least value>": family train, rearranged or random (the random-<N> corridors
    # pooled); metric finish (share of flights that pass all nine obstacles), eq2 (Equation 2) or distance (m); each
    # held by the IQM over the first `seeds` seeds. A list, so that a recipe inheriting another replaces its bars
    bars: list[str] = field(default_factory=list)
    seeds: int = 3  # the seeds the bars are held over (IQM of the first `seeds` seeds)
    # what the recipe changes against the paper's method, one short phrase each (the docs' recipe table)
    departures: list[str] = field(default_factory=list)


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


MAX_SEED = 2**63 - 1  # torch.manual_seed's and numpy's seeds both take any integer in 0..MAX_SEED


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _positive(name: str, value, *, integer: bool = False, allow_zero: bool = False) -> None:
    """A finite number (an ``int`` when ``integer``) > 0, or >= 0 with ``allow_zero``; bools are refused."""
    ok = (isinstance(value, int) and not isinstance(value, bool)) if integer else _is_number(value)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if not ok:
        kind = "integer" if integer else "number"
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite {kind} {bound}, got {value!r}")


def _optional_positive(name: str, value) -> None:
    if value is not None and not (isinstance(value, int) and not isinstance(value, bool) and value > 0):
        raise ValueError(f"{name} must be a positive integer or null (None), got {value!r}")


def _seed(name: str, value) -> None:
    if not (isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_SEED):
        raise ValueError(f"{name} must be a non-negative integer (0..2**63-1), got {value!r}")


def _choice(name: str, value, accepted) -> None:
    if not isinstance(value, str) or value not in accepted:
        raise ValueError(f"{name}: unknown {value!r}; accepted: {list(accepted)}")


def _text(name: str, value, *, optional: bool = False) -> None:
    if optional and value is None:
        return
    if not isinstance(value, str) or not value.strip():
        extra = " or null (None)" if optional else ""
        raise ValueError(f"{name} must be a non-empty string{extra}, got {value!r}")


def _flag(name: str, value) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be true or false, got {value!r}")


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
    _validate_eval_layouts(cfg.eval.layouts)
    _flag("eval.video", cfg.eval.video)
    if cfg.eval.video and not cfg.eval.final_flights:
        raise ValueError("eval.video=true records a flight after the final evaluation; it needs eval.final_flights > 0")
    validate_plan(cfg.plan)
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
    _choice("env.finish", env.finish, FINISHES)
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


EVAL_LAYOUTS = ("train", "shuffled", "random")  # eval.layouts: the corridors a checkpoint may be selected on


def _validate_eval_layouts(layouts) -> None:
    if layouts is None:
        return
    if not isinstance(layouts, list | tuple) or not layouts:
        raise ValueError(f"eval.layouts must be a non-empty list of {list(EVAL_LAYOUTS)} or null, got {layouts!r}")
    for name in layouts:
        if name == "rearranged":
            raise ValueError(
                "eval.layouts: 'rearranged' is a test corridor; a checkpoint chosen on it would be scored on its own "
                f"selection corridor. Accepted: {list(EVAL_LAYOUTS)}"
            )
        if name not in EVAL_LAYOUTS:
            raise ValueError(f"eval.layouts: unknown {name!r}; accepted: {list(EVAL_LAYOUTS)}")
    if len(set(layouts)) != len(layouts):
        raise ValueError(f"eval.layouts names a corridor twice: {list(layouts)}")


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


def corridor_of(stem: str) -> tuple[str | tuple[int, ...], int | None]:
    """A test corridor's name -> ``(layout, layout_seed)``: ``train`` -> ``("train", None)``, ``random-1001`` ->
    ``("random", 1001)``, ``7-5-8`` -> ``((7, 5, 8), None)``.

    Raises:
        ValueError: a name that is neither a fixed layout nor ``random-<N>`` / ``shuffled-<N>``.
    """
    accepted = "train, rearranged, an order of obstacle ids such as 7-5-8, or random-<N> / shuffled-<N> (N >= 0)"
    if not isinstance(stem, str):
        raise ValueError(f"a test corridor is a name ({accepted}), got {stem!r}")
    match = re.fullmatch(r"(random|shuffled)-(\d+)", stem)
    if match:
        return match.group(1), int(match.group(2))
    try:
        layout = parse_order(stem)
    except ValueError as err:
        raise ValueError(f"unknown test corridor {stem!r}: {err}; accepted: {accepted}") from None
    if layout in DRAWN_LAYOUTS:
        raise ValueError(f"test corridor {stem!r} is drawn anew at every flight; name a fixed one: {accepted}")
    return layout, None


def parse_bar(text: str) -> tuple[str, str, float]:
    """``"train.finish >= 0.9"`` -> ``("train", "finish", 0.9)``.

    Raises:
        ValueError: another shape, an unknown family or metric, or a share outside [0, 1].
    """
    accepted = f"'<family>.<metric> >= <value>', family in {list(BAR_FAMILIES)}, metric in {list(BAR_METRICS)}"
    match = re.fullmatch(r"\s*(\w+)\.(\w+)\s*>=\s*([0-9.]+)\s*", text) if isinstance(text, str) else None
    if match is None:
        raise ValueError(f"plan.bars: cannot read {text!r}; accepted: {accepted}")
    family, metric = match.group(1), match.group(2)
    _choice("plan.bars (corridor family)", family, BAR_FAMILIES)
    _choice(f"plan.bars ({text!r}: metric)", metric, BAR_METRICS)
    try:
        value = float(match.group(3))
    except ValueError:
        raise ValueError(f"plan.bars: {match.group(3)!r} in {text!r} is not a number") from None
    if metric != "distance" and value > 1:
        raise ValueError(f"plan.bars: {family}.{metric} is a share in [0, 1], got {value!r}")
    return family, metric, value


def validate_plan(plan: PlanConfig) -> PlanConfig:
    """Check a recipe's evaluation plan; ``ValueError`` naming the field and what is accepted."""
    _text("plan.recipe", plan.recipe)
    _choice("plan.checkpoint", plan.checkpoint, PLAN_CHECKPOINTS)
    if not isinstance(plan.corridors, list | tuple) or not plan.corridors:
        raise ValueError(f"plan.corridors must be a non-empty list of test corridors, got {plan.corridors!r}")
    for stem in plan.corridors:
        try:
            corridor_of(stem)
        except ValueError as err:
            raise ValueError(f"plan.corridors: {err}") from None
    if len(set(plan.corridors)) != len(plan.corridors):
        raise ValueError(f"plan.corridors names a corridor twice: {list(plan.corridors)}")
    _seed("plan.seed", plan.seed)
    _positive("plan.seeds", plan.seeds, integer=True)
    if not isinstance(plan.bars, list | tuple):
        raise ValueError(f"plan.bars must be a list of '<family>.<metric> >= <value>', got {plan.bars!r}")
    seen = set()
    for text in plan.bars:
        family, metric, _ = parse_bar(text)
        if (family, metric) in seen:
            raise ValueError(f"plan.bars states {family}.{metric} twice")
        seen.add((family, metric))
        if family == "random" and not any(corridor_of(s)[0] == "random" for s in plan.corridors):
            raise ValueError("plan.bars: random holds on held-out random corridors; add random-<N> to plan.corridors")
        if family != "random" and family not in plan.corridors:
            raise ValueError(f"plan.bars: {family} is not a corridor the plan flies; add it to plan.corridors")
    if not isinstance(plan.departures, list | tuple) or not all(isinstance(d, str) and d for d in plan.departures):
        raise ValueError(f"plan.departures must be a list of non-empty strings, got {plan.departures!r}")
    return plan
