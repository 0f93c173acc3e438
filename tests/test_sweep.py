"""A Hydra multirun over model x seed with the local parallel (joblib) launcher, aggregated by one command; the run
folder each job of a sweep gets."""

import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import open_dict

from torchrl_vaenav.checkpoint import save_vae
from torchrl_vaenav.config import TrainConfig
from torchrl_vaenav.models import ConvVAE

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_joblib_sweep_then_report(tmp_path):
    runs = tmp_path / "runs"
    sweep = subprocess.run(
        [
            sys.executable,
            "recipes/train.py",
            "-m",
            "hydra/launcher=joblib",
            "hydra.launcher.n_jobs=2",
            "preset=smoke",
            "model=single",
            "seed=0,1",
            "eval.final_flights=2",
            "logger.group=sweep-test",
            f"hydra.sweep.dir={tmp_path / 'multirun'}",
            f"output_dir={runs}/${{model.name}}__${{seed}}",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert sweep.returncode == 0, sweep.stderr[-3000:]
    assert sorted(p.name for p in runs.iterdir()) == ["single__0", "single__1"]
    study, out, img = tmp_path / "study", tmp_path / "results.md", tmp_path / "img"
    report = subprocess.run(
        [
            *(sys.executable, "recipes/report.py", "--collect", runs, "--study", study, "--out", out, "--img", img),
            "-d0",
            "--recipes",
            "none",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert report.returncode == 0, report.stderr[-3000:]
    text = out.read_text()
    assert "| single | 2 |" in text  # two seeds of one model, aggregated with intervals over seeds


def _compose(*overrides) -> TrainConfig:
    """The recipe's configuration for ``overrides``, as a multirun job resolves it (``hydra.mode=MULTIRUN``:
    Hydra computes ``job.override_dirname`` while composing)."""
    sys.path.insert(0, str(ROOT / "recipes"))
    try:
        from train import to_config
    finally:
        sys.path.pop(0)
    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base="1.3"):
        cfg = compose("train", overrides=[*overrides, "hydra.mode=MULTIRUN"], return_hydra_config=True)
        HydraConfig.instance().set_config(cfg)
        with open_dict(cfg):
            del cfg["hydra"]
        return to_config(cfg)


def test_a_sweep_value_holding_a_path_gives_one_run_folder(tmp_path):
    vae = save_vae(tmp_path / "results" / "a" / "vae.pt", ConvVAE())
    cfg = _compose(f"vae.init={vae}", "optim.actor_lr=0.001")
    encoded = str(vae).replace("/", "%2F")
    assert cfg.output_dir.endswith(f"__stm__0__optim.actor_lr=0.001,vae.init={encoded}")
    assert Path(cfg.output_dir).parent == Path("runs"), "the job's folder sits in runs/, not nested below it"


def test_job_suffix():
    sys.path.insert(0, str(ROOT / "recipes"))
    try:
        from train import job_suffix
    finally:
        sys.path.pop(0)
    assert job_suffix(RunMode.MULTIRUN, "vae.init=results/a/vae.pt") == "__vae.init=results%2Fa%2Fvae.pt"
    assert job_suffix(RunMode.MULTIRUN, "vae.init=C:\\a\\vae.pt") == "__vae.init=C:%5Ca%5Cvae.pt"
    assert job_suffix(RunMode.MULTIRUN, "optim.actor_lr=0.001") == "__optim.actor_lr=0.001"
    assert job_suffix(RunMode.MULTIRUN, "") == "" and job_suffix(RunMode.RUN, "vae.init=a/b.pt") == ""
