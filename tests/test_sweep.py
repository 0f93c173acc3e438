"""A Hydra multirun over model x seed with the local parallel (joblib) launcher, aggregated by one command."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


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
