"""``validate`` checks every field of ``TrainConfig`` up front, naming the field and what is accepted."""

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import open_dict

from torchrl_vaenav.config import TrainConfig, error_line, selection_score, validate
from torchrl_vaenav.plan_config import corridor_of, parse_bar

ROOT = Path(__file__).resolve().parents[1]
NAN, INF = math.nan, math.inf
NUMBER = "must be a finite number"
INTEGER = "must be a finite integer"
SEED = r"must be a non-negative integer \(0\.\.2\*\*63-1\)"
OPTIONAL = r"must be a positive integer or null \(None\)"

BAD = [  # (field, value, message)
    (
        "env.layout",
        "maze",
        r"env\.layout: unknown layout 'maze'; accepted: one of \['train', 'rearranged', 'random', 'shuffled'\]",
    ),
    ("env.layout", "²", r"env\.layout: unknown layout '²'; accepted: .*dash-separated string such as '7-5-8'"),
    ("env.layout", "1-1", r"env\.layout: layout \[1, 1\] repeats ids \[1\]"),
    ("env.layout", "0-12", r"env\.layout: layout \[0, 12\] has ids outside 1\.\.9"),
    ("env.layout", [7, 5, 8], r"env\.layout must be a string \(a layout name or dash-separated ids"),
    ("env.control_hz", 0.0, f"env.control_hz {NUMBER} > 0, got 0.0"),
    ("env.control_hz", NAN, f"env.control_hz {NUMBER} > 0, got nan"),
    ("env.imu_noise", -0.1, f"env.imu_noise {NUMBER} >= 0, got -0.1"),
    ("env.imu_noise", INF, f"env.imu_noise {NUMBER} >= 0, got inf"),
    ("env.start_jitter", -0.3, f"env.start_jitter {NUMBER} >= 0"),
    ("env.start_jitter", 1.5, r"env\.start_jitter must be at most 1\.0 m, got 1\.5"),
    ("env.max_steps", 0, f"env.max_steps {OPTIONAL}, got 0"),
    ("env.max_steps", 2.5, f"env.max_steps {OPTIONAL}, got 2.5"),
    ("env.start_spread", -0.5, f"env.start_spread {NUMBER} >= 0, got -0.5"),
    ("env.start_spread", 1.5, r"env\.start_spread must be a share in \[0, 1\], got 1\.5"),
    ("env.start_weights", 0.5, r"env\.start_weights must be null or a list of weights, one per obstacle slot 2\.\.9"),
    (
        "env.start_obstacle_weights",
        3,
        r"env\.start_obstacle_weights must be null or a list of weights, one per obstacle O1",
    ),
    ("env.train_share", -0.5, f"env.train_share {NUMBER} >= 0, got -0.5"),
    ("env.train_share", 0.5, r"env\.layout must be one of \['random', 'shuffled'\], got 'train'"),
    ("env.shuffled_share", -0.5, f"env.shuffled_share {NUMBER} >= 0, got -0.5"),
    ("vae.depth_range", 0.0, f"vae.depth_range {NUMBER} > 0, got 0.0"),
    ("vae.depth_range", 12.0, r"vae\.depth_range must be at most the camera's far plane, 10\.0 m, got 12\.0"),
    ("env.shuffled_share", 1.5, r"env\.shuffled_share must be a share in \[0, 1\], got 1\.5"),
    ("env.shuffled_share", 0.5, r"env\.layout must be 'random', got 'train'"),
    ("env.curriculum", [[100, 0.5, 0.0]], r"env\.curriculum\[0\] \(stage until 100 frames\): .*got 'train'"),
    ("env.finish", "bonus", r"env\.finish: unknown 'bonus'; accepted: \['terminal', 'truncate'\]"),
    ("model.name", "resnet", r"model\.name: unknown model 'resnet'; accepted: \['single'"),
    ("model.name", ["stm"], r"model\.name: unknown model \['stm'\]"),
    ("model.frames", 0, f"model.frames {INTEGER} > 0, got 0"),
    ("model.trunk", "tied", r"model\.trunk must be one of \['shared', 'separate'\] or null"),
    ("model.trunk", "shared", r"model\.trunk='shared' shares the MobileNetV2 of model\.name='mobilenet'; 'stm'"),
    ("model.frames", 4.0, f"model.frames {INTEGER} > 0, got 4.0"),
    ("vae.beta", -1.0, f"vae.beta {NUMBER} > 0"),
    ("vae.lr", NAN, f"vae.lr {NUMBER} > 0, got nan"),
    ("vae.batch_size", 0, f"vae.batch_size {INTEGER} > 0"),
    ("vae.update_every", True, f"vae.update_every {INTEGER} > 0, got True"),
    ("vae.warmup_updates", -1, f"vae.warmup_updates {INTEGER} >= 0, got -1"),
    ("vae.freeze_after", 0, f"vae.freeze_after {OPTIONAL}, got 0"),
    ("vae.refresh_every", -5, f"vae.refresh_every {OPTIONAL}, got -5"),
    ("vae.concurrent", "yes", "vae.concurrent must be true or false, got 'yes'"),
    ("vae.init", "", r"vae\.init must be a non-empty string or null \(None\), got ''"),
    ("vae.init", "no/such/vae.pt", r"vae\.init: no file at 'no/such/vae\.pt'"),
    ("vae.train", 0, "vae.train must be true or false, got 0"),
    ("collector.total_frames", 0, f"collector.total_frames {INTEGER} > 0"),
    ("collector.frames_per_batch", 1e3, f"collector.frames_per_batch {INTEGER} > 0, got 1000.0"),
    ("collector.init_random_frames", -1, f"collector.init_random_frames {INTEGER} >= 0"),
    ("collector.exploration", "eps", r"collector\.exploration: unknown 'eps'; accepted: \['gaussian', 'ou'\]"),
    ("collector.exploration_scale", -0.2, f"collector.exploration_scale {NUMBER} >= 0"),
    ("collector.exploration_final_scale", -0.1, f"collector.exploration_final_scale {NUMBER} >= 0"),
    (
        "collector.exploration_final_scale",
        0.5,
        r"collector\.exploration_final_scale \(0\.5\) must be at most collector\.exploration_scale \(0\.2\)",
    ),
    ("eval.layouts", ["train", "rearranged"], "eval.layouts: 'rearranged' is a test corridor; a checkpoint chosen"),
    ("eval.layouts", ["7-5-8-9-2-1-6-4-3"], r"'7-5-8-9-2-1-6-4-3' is a test corridor \(the rearranged corridor\)"),
    (
        "eval.layouts",
        "train",
        r"eval\.layouts must be a non-empty list of \['train', 'random', 'shuffled'\], random-<N>",
    ),
    ("eval.layouts", ["random-x"], r"eval\.layouts: unknown test corridor 'random-x'"),
    ("eval.layouts", ["random-9..3"], r"eval\.layouts: the range 'random-9\.\.3' runs backwards"),
    ("eval.layouts", ["random-1..3", "random-2"], r"eval\.layouts names a corridor twice"),
    ("optim.lr_final_scale", -0.1, f"optim.lr_final_scale {NUMBER} >= 0"),
    ("optim.lr_final_scale", 1.5, r"optim\.lr_final_scale must be a share in \[0, 1\] of the learning rates"),
    ("optim.mirror", 1.5, r"optim\.mirror must be a share in \[0, 1\] of each TD3 batch"),
    ("optim.mirror", True, f"optim.mirror {NUMBER} >= 0"),
    ("collector.num_workers", 0, f"collector.num_workers {INTEGER} > 0"),
    (
        "collector.num_workers",
        3,
        r"collector\.frames_per_batch \(200\) must be a multiple of collector\.num_workers \(3\)",
    ),
    ("collector.backend", "mpi", r"collector\.backend: unknown 'mpi'; accepted: \['local', 'ray'\]"),
    ("collector.encode", None, r"collector\.encode: unknown None; accepted: \['main', 'worker'\]"),
    ("replay_buffer.capacity", 0, f"replay_buffer.capacity {INTEGER} > 0"),
    (
        "replay_buffer.capacity",
        100,
        r"replay_buffer\.batch_size \(128\) is larger than replay_buffer\.capacity \(100\)",
    ),
    ("replay_buffer.batch_size", -1, f"replay_buffer.batch_size {INTEGER} > 0"),
    ("replay_buffer.checkpoint", "yes", r"replay_buffer\.checkpoint must be true or false, got 'yes'"),
    ("replay_buffer.keep_last_dump", 1, r"replay_buffer\.keep_last_dump must be true or false, got 1"),
    ("optim.actor_lr", 0.0, f"optim.actor_lr {NUMBER} > 0"),
    ("optim.critic_lr", INF, f"optim.critic_lr {NUMBER} > 0, got inf"),
    ("optim.gamma", 1.0, r"optim\.gamma must lie in \(0, 1\), got 1\.0"),
    ("optim.gamma", None, f"optim.gamma {NUMBER} > 0, got None"),
    ("optim.tau", 1.5, r"optim\.tau must be at most 1, got 1\.5"),
    ("optim.utd_ratio", "1", f"optim.utd_ratio {NUMBER} > 0, got '1'"),
    ("optim.policy_noise", NAN, f"optim.policy_noise {NUMBER} >= 0, got nan"),
    ("optim.policy_noise", -0.2, f"optim.policy_noise {NUMBER} >= 0, got -0.2"),
    ("optim.noise_clip", INF, f"optim.noise_clip {NUMBER} >= 0, got inf"),
    ("optim.noise_clip", -0.5, f"optim.noise_clip {NUMBER} >= 0, got -0.5"),
    ("optim.n_steps", 0, f"optim.n_steps {INTEGER} > 0, got 0"),
    ("optim.compile", "true", r"optim\.compile must be true or false, got 'true'"),
    ("logger.backend", "tensorboard", r"logger\.backend: unknown 'tensorboard'; accepted: \['wandb', 'csv'\]"),
    ("logger.project", "", r"logger\.project must be a non-empty string, got ''"),
    ("logger.project", None, r"logger\.project must be a non-empty string, got None"),
    ("logger.mode", "cloud", r"logger\.mode: unknown 'cloud'; accepted: \['offline', 'online', 'disabled'\]"),
    ("logger.group", "  ", r"logger\.group must be a non-empty string or null \(None\), got '  '"),
    ("eval.every_frames", 0, f"eval.every_frames {INTEGER} > 0"),
    ("eval.flights", 0, f"eval.flights {INTEGER} > 0"),
    ("eval.seed", -1, f"eval.seed {SEED}, got -1"),
    ("eval.seed", 2**64, f"eval.seed {SEED}, got {2**64}"),
    ("eval.final_flights", -1, f"eval.final_flights {INTEGER} >= 0"),
    ("eval.final_workers", 0, f"eval.final_workers {INTEGER} > 0"),
    ("eval.video", "yes", r"eval\.video must be true or false, got 'yes'"),
    ("eval.select", "best", r"eval\.select must be one of \['eq2', 'finish'\] \(how best\.pt is chosen .*got 'best'"),
    ("seed", -1, f"seed {SEED}, got -1"),
    ("seed", 0.5, f"seed {SEED}, got 0.5"),
    ("output_dir", "", r"output_dir must be a non-empty string, got ''"),
    ("resume", "yes", r"resume must be true or false, got 'yes'"),
    ("checkpoint_every", 0, f"checkpoint_every {INTEGER} > 0"),
    ("progress", 1, r"progress must be true or false, got 1"),
    ("device", "tpu", r"device: unknown 'tpu'; accepted: 'auto', 'cpu', 'cuda', 'cuda:N'"),
    ("plan.recipe", "", r"plan\.recipe must be a non-empty string, got ''"),
    ("plan.checkpoint", "final", r"plan\.checkpoint: unknown 'final'; accepted: \['latest', 'best'\]"),
    ("plan.corridors", [], r"plan\.corridors must be a non-empty list of test corridors"),
    ("plan.corridors", ["random"], r"plan\.corridors: test corridor 'random' is drawn anew at every flight"),
    ("plan.corridors", ["random-x"], r"plan\.corridors: unknown test corridor 'random-x'.*accepted: train"),
    ("plan.corridors", ["train", "train"], r"plan\.corridors names a corridor twice"),
    ("plan.corridors", ["random-1..3", "random-3"], r"plan\.corridors names a corridor twice"),
    ("plan.corridors", ["random-3..1"], r"plan\.corridors: the range 'random-3\.\.1' runs backwards"),
    ("plan.flights", {"random-1": 30}, r"plan\.flights: 'random-1' names random-1, not a corridor of plan\.corridors"),
    ("plan.flights", {"train": 0}, f"plan.flights\\['train'\\] {INTEGER} > 0, got 0"),
    ("plan.flights", {"train": 2.5}, f"plan.flights\\['train'\\] {INTEGER} > 0, got 2.5"),
    ("plan.flights", ["train"], r"plan\.flights must be a mapping"),
    ("plan.sets", {"dev": ["random-1"]}, r"plan\.sets\.dev: random-1 is not a corridor of plan\.corridors"),
    ("plan.sets", {"dev": []}, r"plan\.sets\.dev is empty"),
    ("plan.sets", {"Dev": ["train"]}, r"plan\.sets: 'Dev' is not a set name"),
    ("plan.sets", {"random": ["train"]}, r"plan\.sets: 'random' is not a set name.*none of \['train'"),
    ("plan.sets", {"dev": ["train", "train"]}, r"plan\.sets\.dev names a corridor twice"),
    ("plan.seed", -1, f"plan.seed {SEED}, got -1"),
    ("plan.seeds", 0, f"plan.seeds {INTEGER} > 0, got 0"),
    ("plan.bars", ["train.finish > 0.9"], r"plan\.bars: cannot read 'train\.finish > 0\.9'; accepted: '<family>"),
    ("plan.bars", ["train.speed >= 1"], r"plan\.bars \('train\.speed >= 1': metric\): unknown 'speed'"),
    ("plan.bars", ["train.finish >= 1.5"], r"plan\.bars: train\.finish is a share in \[0, 1\], got 1\.5"),
    ("plan.bars", ["random.finish >= 0.8"], r"plan\.bars: random holds on held-out random corridors; add random-<N>"),
    ("plan.bars", ["train.eq2 >= 0.9", "train.eq2 >= 0.8"], r"plan\.bars states train\.eq2 twice"),
    ("plan.bars", ["fresh.eq2 >= 0.9"], r"plan\.bars \(corridor family or set\): unknown 'fresh'"),
    ("plan.departures", [""], r"plan\.departures must be a list of non-empty strings"),
    ("plan.check", ["rearranged"], r"plan\.check's rearranged and plan\.corridors' rearranged both name rearranged"),
    ("plan.check", ["random-2..1"], r"plan\.check: the range 'random-2\.\.1' runs backwards"),
    ("plan.check_flights", 0, f"plan.check_flights {INTEGER} > 0, got 0"),
]


def fields(obj, prefix=""):
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from fields(value, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}"


def configured(path, value) -> TrainConfig:
    cfg = TrainConfig()
    group, _, name = path.rpartition(".")
    setattr(getattr(cfg, group) if group else cfg, name, value)
    return cfg


@pytest.mark.parametrize(("path", "value", "match"), BAD, ids=[f"{p}={v!r}" for p, v, _ in BAD])
def test_bad_values_name_the_field(path, value, match):
    with pytest.raises(ValueError, match=match):
        validate(configured(path, value))


def test_every_field_has_a_bad_value():
    assert set(fields(TrainConfig())) == {path for path, _, _ in BAD}


@pytest.mark.parametrize(
    ("path", "value"),
    [
        ("env.layout", "7-5-8-9-2-1-6-4-3"),
        ("env.layout", "3"),
        ("env.layout", "random"),
        ("env.imu_noise", 0),
        ("env.start_jitter", 1.0),
        ("env.max_steps", 50),
        ("optim.policy_noise", 0.0),
        ("optim.noise_clip", 0),
        ("seed", 0),
        ("eval.seed", 2**63 - 1),
        ("logger.group", None),
        ("logger.group", "sweep"),
        ("vae.freeze_after", None),
        ("eval.layouts", ["train", "shuffled", "random"]),
        ("eval.layouts", ["random-3001..3020"]),
        ("eval.layouts", ["train", "random-1001", "shuffled-4", "7-5-8"]),
        ("plan.corridors", ["train", "random-5001..5010"]),
        ("plan.corridors", ["rearranged", "random-1001"]),
        ("optim.lr_final_scale", 0.0),
        ("optim.mirror", 1.0),
    ],
)
def test_good_values_are_kept_as_given(path, value):
    cfg = validate(configured(path, value))
    group, _, name = path.rpartition(".")
    assert getattr(getattr(cfg, group) if group else cfg, name) == value


def to_config(*overrides) -> TrainConfig:
    sys.path.insert(0, str(ROOT / "recipes"))
    try:
        from train import to_config as hydra_to_config
    finally:
        sys.path.pop(0)
    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base="1.3"):
        cfg = compose("train", overrides=list(overrides), return_hydra_config=True)
        HydraConfig.instance().set_config(cfg)  # what @hydra.main does: ${hydra:...} resolves
        with open_dict(cfg):
            del cfg["hydra"]
        return hydra_to_config(cfg)


RECIPES = sorted(p.stem for p in (ROOT / "recipes" / "config" / "recipe").glob("*.yaml"))


@pytest.mark.parametrize("recipe", RECIPES)
def test_every_recipe_composes_validates_and_names_itself(recipe):
    cfg = to_config(f"recipe={recipe}")
    assert cfg.plan.recipe == recipe and cfg.output_dir == f"runs/{recipe}__{cfg.model.name}__0"
    assert cfg.plan.bars, f"recipe {recipe} declares no bars"


def test_a_recipe_inherits_through_its_defaults_list_and_replaces_the_bars():
    paper, frozen, spread = (to_config(f"recipe={r}") for r in ("paper", "frozen", "spread"))
    assert paper == validate(dataclasses.replace(TrainConfig(), output_dir=paper.output_dir, plan=paper.plan))
    # spread is frozen (its defaults list) plus spread starts; its own bars replace frozen's
    assert (spread.vae.train, spread.vae.init, spread.optim.n_steps) == (False, frozen.vae.init, 3)
    assert spread.env.start_spread == 0.5 and frozen.env.start_spread == 0.0
    assert not any(bar.startswith("rearranged") for bar in spread.plan.bars)
    assert Path(frozen.vae.init).is_file() and Path(frozen.vae.init).parent == ROOT / "recipes" / "vae"


def test_an_unknown_frozen_vae_is_refused_with_the_shipped_ones():
    with pytest.raises(Exception, match=r"no frozen VAE 'nope'.*accepted: \['bothnear4', 'near4', 'spread'\]"):
        to_config("recipe=frozen", "vae.init=${vaenav_vae:nope}")


@pytest.mark.parametrize(
    ("stem", "parsed"),
    [("train", ("train", None)), ("random-1001", ("random", 1001)), ("7-5-8", ((7, 5, 8), None))],
)
def test_corridor_of_a_test_corridor_name(stem, parsed):
    assert corridor_of(stem) == parsed


def test_parse_bar():
    assert parse_bar("random.distance >= 34") == ("random", "distance", 34.0, False)
    assert parse_bar("every train.finish >= 0.7") == ("train", "finish", 0.7, True)
    with pytest.raises(ValueError, match=r"cannot read 'each train\.finish >= 0\.7'; accepted: .*'every <family>"):
        parse_bar("each train.finish >= 0.7")


def test_an_explicit_layout_from_the_command_line():
    cfg = to_config("env.layout=7-5-8-9-2-1-6-4-3")
    assert cfg.env.layout == "7-5-8-9-2-1-6-4-3" and cfg.output_dir == "runs/paper__stm__0"  # <recipe>__<model>
    assert to_config("env.layout=3").env.layout == "3"  # Hydra reads an int; the str field keeps "3"
    with pytest.raises(ValueError, match=r"env\.layout: layout \[7, 7\] repeats ids \[7\]"):
        to_config("env.layout=7-7")


def test_error_line_is_one_line():
    from omegaconf import OmegaConf
    from omegaconf.errors import ValidationError

    with pytest.raises(ValidationError) as info:
        OmegaConf.merge(OmegaConf.structured(TrainConfig), {"optim": {"policy_noise": "abc"}})
    assert error_line(info.value).startswith("optim.policy_noise: Value 'abc' of type 'str' could not be converted")
    assert "\n" not in error_line(info.value)
    assert error_line(ValueError("a\n  b")) == "a; b"


def train(*args):
    return subprocess.run(
        [sys.executable, "recipes/train.py", *args], cwd=ROOT, capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("optim.policy_noise=nan", f"error: optim.policy_noise {NUMBER} >= 0, got nan"),
        ("seed=-1", "error: seed must be a non-negative integer (0..2**63-1), got -1"),
        ("eval.seed=-1", "error: eval.seed must be a non-negative integer (0..2**63-1), got -1"),
        (
            "env.layout='²'",
            "error: env.layout: unknown layout '²'; accepted: one of ['train', 'rearranged', 'random', 'shuffled']",
        ),
    ],
)
def test_train_recipe_refuses_bad_values_in_one_line(tmp_path, override, message):
    out = train("preset=smoke", f"output_dir={tmp_path}/run", override)
    assert out.returncode == 2, out.stderr[-2000:]
    # pybullet's C extension prints its build time when imported; everything else is the one error line
    lines = [line for line in out.stderr.strip().splitlines() if not line.startswith("pybullet build time")]
    assert len(lines) == 1 and lines[0].startswith(message), out.stderr
    assert not (tmp_path / "run" / "latest.pt").exists() and "env frames" not in out.stdout


def test_compile_is_refused_for_mobilenet():
    cfg = TrainConfig()
    cfg.model.name, cfg.optim.compile = "mobilenet", True
    with pytest.raises(ValueError, match=r"optim\.compile=true runs the losses of the latent models .* 'mobilenet'"):
        validate(cfg)


def test_train_and_shuffled_shares_sum_to_at_most_one():
    cfg = TrainConfig()
    cfg.env.layout, cfg.env.train_share, cfg.env.shuffled_share = "random", 0.6, 0.5
    with pytest.raises(ValueError, match=r"env\.train_share \+ env\.shuffled_share must be at most 1 .* 0\.6 \+ 0\.5"):
        validate(cfg)
    cfg.env.shuffled_share = 0.4
    validate(cfg)


def test_eval_select_ranks_by_eq2_or_by_the_finish_share():
    # the pilot that stops at one obstacle (Eq. 2 high, no finish) against one that finishes a tenth of its flights
    stops = {"success_rate": 0.0, "average_avoidance_rate": 0.9, "average_distance_m": 30.0}
    finishes = {"success_rate": 0.1, "average_avoidance_rate": 0.6, "average_distance_m": 25.0}
    assert selection_score(stops, "eq2") > selection_score(finishes, "eq2")
    assert selection_score(finishes, "finish") > selection_score(stops, "finish")
    # under finish, Eq. 2 breaks a tie of finish shares, then the distance
    tied = {**finishes, "average_avoidance_rate": 0.61}
    assert selection_score(tied, "finish") > selection_score(finishes, "finish")
    longer = {**finishes, "average_distance_m": 26.0}
    assert selection_score(longer, "finish") > selection_score(finishes, "finish")
    # one flight more that finishes, of 40, 100 or 1,000, outweighs any Eq. 2 and distance
    best_rest = {"success_rate": 0.1, "average_avoidance_rate": 1.0, "average_distance_m": 36.0}
    for flights in (40, 100, 1000):
        one_more = {**finishes, "success_rate": 0.1 + 1 / flights}
        assert selection_score(one_more, "finish") > selection_score(best_rest, "finish")
    with pytest.raises(ValueError, match="eval.select must be one of"):
        selection_score(stops, "best")
