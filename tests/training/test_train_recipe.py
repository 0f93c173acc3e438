"""recipes/train.py's Hydra wiring: the typed schema, the run folders of single runs and sweeps."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import yaml

from torchrl_vaenav.config import TrainConfig

ROOT = Path(__file__).resolve().parents[2]
TRAIN = ROOT / "recipes" / "train.py"
CONFIG = ROOT / "recipes" / "config"


def _train(*overrides, cwd=ROOT, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(TRAIN), *map(str, overrides)], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )


def test_help_lists_groups_and_fields():
    out = _train("--help")
    assert out.returncode == 0, out.stderr
    assert "torchrl_vaenav.config.TrainConfig" in out.stdout
    assert "model: continuous, mobilenet, single, stm" in out.stdout
    assert "refresh_every: null" in out.stdout and "init_random_frames: 3000" in out.stdout


def test_type_errors_fail_at_composition():
    out = _train("optim.actor_lr=fast")
    assert out.returncode != 0
    assert "Error merging override optim.actor_lr=fast" in out.stderr
    assert "could not be converted to Float" in out.stderr
    out = _train("optim.actor_rate=1e-3")
    assert out.returncode != 0 and "Key 'actor_rate' not in 'OptimConfig'" in out.stderr


def _defaults(node) -> dict:
    return {
        f.name: _defaults(v) if dataclasses.is_dataclass(v := getattr(node, f.name)) else v
        for f in dataclasses.fields(node)
    }


def _restated(data: dict, defaults: dict, prefix="") -> list[str]:
    out = []
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(defaults.get(key), dict):
            out += _restated(value, defaults[key], f"{prefix}{key}.")
        elif key in defaults and defaults[key] == value:
            out.append(prefix + key)
    return out


def test_yaml_restates_no_dataclass_default():
    defaults = _defaults(TrainConfig())
    restated = _restated(yaml.safe_load((CONFIG / "train.yaml").read_text()), defaults)
    for path in [*CONFIG.glob("model/*.yaml"), CONFIG / "preset" / "default.yaml"]:
        data = yaml.safe_load(path.read_text()) or {}
        if path.parent.name == "model":  # a model option names its model, even the default one
            restated += [f"{path.name}: {key}" for key in _restated(data, defaults["model"]) if key != "name"]
        else:
            restated += [f"{path.name}: {key}" for key in _restated(data, defaults)]
    assert restated == [], "defaults belong to torchrl_vaenav/config.py only"


def test_run_folders_single_and_multirun(tmp_path):
    """Two jobs that differ in optim.actor_lr: two run folders; a single run keeps runs/<recipe>__<model>__<seed>."""
    single = _train("model=single", "seed=3", "optim.actor_lr=1e-3", "--cfg", "job", "--resolve")
    assert single.returncode == 0, single.stderr
    cfg = yaml.safe_load(single.stdout)
    assert cfg["output_dir"] == "runs/paper__single__3" and cfg["logger"]["group"] is None
    out = _train(
        "-m",
        "model=single",
        "preset=smoke",
        "optim.actor_lr=1e-3,3e-4",
        "collector.total_frames=200",
        "collector.init_random_frames=100",
        "optim.utd_ratio=0.2",
        "eval.final_flights=0",
        "logger.backend=csv",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
        cwd=tmp_path,
        timeout=280,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2
    configs = [json.loads((run / "config.json").read_text()) for run in runs]
    assert sorted(c["optim"]["actor_lr"] for c in configs) == [3e-4, 1e-3]
    for run, c in zip(runs, configs, strict=True):
        assert run.name.startswith("paper__single__0__") and f"optim.actor_lr={c['optim']['actor_lr']}" in run.name
        assert c["logger"]["group"] == str(tmp_path / "sweep")  # the sweep's runs share one wandb group
