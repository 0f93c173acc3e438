"""What an installed package offers: the command line, the optional export extra, the shipped files."""

import subprocess
import sys
import tomllib
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]

# `import onnx` (onnxscript, onnxruntime) fails and find_spec says None, as in an install without the export extra
NO_ONNX = """
import sys
for name in ("onnx", "onnxscript", "onnxruntime"):
    sys.modules[name] = None
"""


def _run(*args, code=None, cwd=ROOT) -> subprocess.CompletedProcess:
    command = [sys.executable, "-c", code] if code else [sys.executable, "-m", "torchrl_vaenav"]
    return subprocess.run([*command, *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_module_help_lists_the_commands(tmp_path):
    out = _run("--help", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "usage: python -m torchrl_vaenav {train,study,evaluate,export,report}" in out.stdout
    out = _run("fly", cwd=tmp_path)
    assert out.returncode == 2
    assert "unknown command 'fly'; accepted: ['train', 'study', 'evaluate', 'export', 'report']" in out.stderr


def test_module_runs_the_recipes(tmp_path):
    out = _run("train", "--help", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "model: continuous, mobilenet, single, stm" in out.stdout
    out = _run("evaluate", "--flights", "0", "--reference", cwd=tmp_path)
    assert out.returncode == 2 and "--flights must be at least 1" in out.stderr


def test_imports_and_export_message_without_onnx(tmp_path):
    imports = NO_ONNX + (
        "import torchrl_vaenav, torchrl_vaenav.envs\n"
        "try:\n    import onnx\nexcept ImportError:\n    print('imported without onnx')\n"
    )
    out = _run(code=imports, cwd=tmp_path)
    assert out.returncode == 0 and "imported without onnx" in out.stdout, out.stderr
    export = NO_ONNX + "import sys, runpy\nsys.argv = ['torchrl_vaenav', 'export', 'x.pt']\n"
    export += "runpy.run_module('torchrl_vaenav', run_name='__main__')\n"
    out = _run(code=export, cwd=tmp_path)
    assert out.returncode == 2
    assert "export needs onnx, onnxscript, onnxruntime" in out.stderr and "torchrl_vaenav[export]" in out.stderr


def test_packaging_metadata():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    setuptools = project["tool"]["setuptools"]
    folders = sorted(".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "torchrl_vaenav").rglob("__init__.py"))
    # the recipes' Hydra config folders (YAML only) are listed too, each shipping its YAML files as package data:
    # unlisted, setuptools warns that it would ignore them ("Package would be ignored")
    configs = sorted(
        ".".join(("torchrl_vaenav", *p.relative_to(ROOT).parts))
        for p in [ROOT / "recipes/config", *(ROOT / "recipes/config").iterdir()]
        if p.is_dir()
    )
    vae = "torchrl_vaenav.recipes.vae"  # the recipes' frozen VAEs, found by the ${vaenav_vae:<name>} resolver
    assert sorted(setuptools["packages"]) == sorted([*folders, "torchrl_vaenav.recipes", *configs, vae])
    assert all(setuptools["package-data"][c] == ["*.yaml"] for c in configs)
    assert "*.pt" in setuptools["package-data"][vae] and list((ROOT / "recipes" / "vae").glob("*.pt"))
    # one console script per command of `python -m torchrl_vaenav`, each a function of its __main__
    import torchrl_vaenav.__main__ as cli

    scripts = project["project"]["scripts"]
    assert scripts == {f"vaenav-{c}": f"torchrl_vaenav.__main__:{c}" for c in cli.COMMANDS}
    assert all(callable(getattr(cli, c)) for c in cli.COMMANDS)
    assert setuptools["package-dir"] == {"torchrl_vaenav.recipes": "recipes"}
    assert "py.typed" in setuptools["package-data"]["torchrl_vaenav"] and (ROOT / "torchrl_vaenav/py.typed").is_file()
    extras = project["project"]["optional-dependencies"]
    assert not any(d.startswith("onnx") for d in project["project"]["dependencies"])
    assert {d.split(">")[0] for d in extras["export"]} == {"onnx", "onnxscript", "onnxruntime"}
    (own,) = [d for d in extras["dev"] if d.startswith("torchrl_vaenav[")]
    assert set(own.removeprefix("torchrl_vaenav[").rstrip("]").split(",")) == {"export", "video"}
    assert any(d.startswith("ray") for d in extras["dev"])
    # the MP4 writer is optional, with bounded versions, and not a core dependency
    assert {d.split(">")[0] for d in extras["video"]} == {"imageio", "imageio-ffmpeg"}
    assert all("<" in d for d in extras["video"])
    assert not any(d.startswith("imageio") for d in project["project"]["dependencies"])
    citation = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    paper = citation["preferred-citation"]
    assert paper["journal"] == "Connection Science" and paper["number"] == "2183828" and paper["year"] == 2023
    assert "MIT License" in (ROOT / "LICENSE").read_text() and "## 0.1.0" in (ROOT / "CHANGELOG.md").read_text()


def test_the_wheel_ships_the_recipes_their_configs_and_frozen_vaes(tmp_path):
    """An installed package can train every recipe: the wheel holds each recipe config and each frozen VAE."""
    import zipfile

    out = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q", "-w", tmp_path],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    (wheel,) = tmp_path.glob("torchrl_vaenav-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for path in [*(ROOT / "recipes" / "config").rglob("*.yaml"), *(ROOT / "recipes" / "vae").glob("*.pt")]:
        assert f"torchrl_vaenav/recipes/{path.relative_to(ROOT / 'recipes').as_posix()}" in names, path
    assert "torchrl_vaenav/recipes/study.py" in names and "torchrl_vaenav/study.py" in names
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "vaenav-study = torchrl_vaenav.__main__:study" in zipfile.ZipFile(wheel).read(entry_points).decode()
