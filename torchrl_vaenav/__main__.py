"""``python -m torchrl_vaenav <train|study|evaluate|export|report> ...``: the recipes, from an installed package.

    python -m torchrl_vaenav train recipe=spread speed=fast       # Hydra overrides, as recipes/train.py
    python -m torchrl_vaenav study recipe=spread seeds=0,1,2      # a recipe's runs over seeds, two at a time
    python -m torchrl_vaenav evaluate runs/train__single__0/latest.pt --flights 10
    python -m torchrl_vaenav export runs/train__single__0/latest.pt --out exported/single   # the export extra
    python -m torchrl_vaenav report --help
    python -m torchrl_vaenav train --help                         # each command's own options

Each command runs the recipe of the same name (``recipes/<command>.py``) with the remaining arguments, as
if it had been started as a script: in a source checkout from ``recipes/``, in an installed wheel from
the copy the wheel ships as ``torchrl_vaenav/recipes/``. Outputs go where the recipe puts them, relative
to the working directory (``runs/`` for training). An installed package also has them as console scripts:
``vaenav-train``, ``vaenav-study``, ``vaenav-evaluate``, ``vaenav-export``, ``vaenav-report``.
"""

from __future__ import annotations

import importlib.util
import runpy
import sys
from pathlib import Path

COMMANDS = {
    "train": "train one model with TD3 and the VAE beside it, then fly its recipe's test flights (Hydra overrides)",
    "study": "a recipe's runs over models and seeds: train or resume each, then fly its plan (two lanes)",
    "evaluate": "fly trained checkpoints (and the scripted reference) on a layout; write the paper's tables",
    "export": "export a checkpoint's perception and policy to ONNX and torch.export, and check both",
    "report": "the reproduction study's report (docs/results.md and its figures) from results/study/",
}
EXPORT_PACKAGES = ("onnx", "onnxscript", "onnxruntime")


def recipe_path(command: str) -> Path:
    """``recipes/<command>.py``: the wheel's copy inside the package, else the source checkout's."""
    package = Path(__file__).resolve().parent
    for folder in (package / "recipes", package.parent / "recipes"):
        if (folder / f"{command}.py").is_file():
            return folder / f"{command}.py"
    raise FileNotFoundError(f"recipe {command!r} not found in {package / 'recipes'} or {package.parent / 'recipes'}")


def missing_export_packages() -> list[str]:
    return [name for name in EXPORT_PACKAGES if importlib.util.find_spec(name) is None]


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = [f"  {name:<{width}}  {text}" for name, text in COMMANDS.items()]
    return "usage: python -m torchrl_vaenav {" + ",".join(COMMANDS) + "} [args ...]\n\ncommands:\n" + "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    command, args = argv[0], argv[1:]
    if command not in COMMANDS:
        print(f"{usage()}\n\nerror: unknown command {command!r}; accepted: {list(COMMANDS)}", file=sys.stderr)
        return 2
    if command == "export" and (missing := missing_export_packages()):
        print(
            f"error: export needs {', '.join(missing)}, which this environment lacks: "
            "pip install 'torchrl_vaenav[export]'",
            file=sys.stderr,
        )
        return 2
    path = recipe_path(command)
    sys.argv = [str(path), *args]  # the recipe parses its own arguments (argparse, or Hydra for train)
    runpy.run_path(str(path), run_name="__main__")  # its SystemExit (the recipe's exit status) passes through
    return 0


def _command(name: str):
    def run() -> int:
        return main([name, *sys.argv[1:]])

    run.__name__ = run.__qualname__ = name
    run.__doc__ = f"The ``vaenav-{name}`` console script: ``python -m torchrl_vaenav {name} ...``."
    return run


train, study, evaluate, export, report = (_command(name) for name in ("train", "study", "evaluate", "export", "report"))


if __name__ == "__main__":
    raise SystemExit(main())
