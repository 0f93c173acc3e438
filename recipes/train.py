"""Train one of the four models with TD3 and the VAE beside it, then evaluate it.

    python recipes/train.py                        # the default stm model at the default budget
    python recipes/train.py model=single preset=quick
    python recipes/train.py recipe=spread speed=fast   # the main job: a pilot that finishes the train corridor
    python recipes/train.py -m model=single,continuous,stm seed=0,1,2   # a sweep (Hydra multirun)
    python recipes/train.py -m optim.actor_lr=1e-3,3e-4                  # one run folder per job
    python recipes/train.py output_dir=runs/stm resume=true             # continue runs/stm/latest.pt (if any)
    python recipes/train.py --help                 # the groups and every field with its default

Configuration groups: env, model, vae, collector, replay_buffer, optim, logger, eval. Their fields and
defaults are :class:`torchrl_vaenav.config.TrainConfig`, registered below as Hydra's schema
(``train_schema``); ``recipes/config`` holds only the wiring: the defaults list, the run folder, the
model and preset choices.

A recipe (``recipe=<name>``: ``recipes/config/recipe/<name>.yaml``) sets what is trained and how it is judged:
its plan's test flights run after training (:func:`torchrl_vaenav.evaluation.plan.fly_plan`). With
``resume=true`` a finished run (``result.json``) is not trained again; the test flights it lacks are flown.
``python -m torchrl_vaenav study recipe=<name> seeds=0,1,2`` drives a recipe's runs over seeds.

A single run writes to ``runs/<recipe>__<model>__<seed>``. In a multirun each job appends its other
overrides (Hydra's ``job.override_dirname``, less the keys already in the name and those that do not
change the run), so ``-m optim.actor_lr=1e-3,3e-4`` gives two folders; its wandb runs share the group
named by the sweep's directory unless ``logger.group`` is set.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from torchrl_vaenav.checkpoint import CheckpointError, write_json_atomic, write_text_atomic
from torchrl_vaenav.config import NOT_LEARNING, TrainConfig, error_line, resume_changes, validate
from torchrl_vaenav.evaluation.plan import fly_check, fly_plan
from torchrl_vaenav.evaluation.tables import flight_summary_line
from torchrl_vaenav.run_logs import counters_record
from torchrl_vaenav.training import train


def job_suffix(mode: RunMode | None, override_dirname: str) -> str:
    """``"__" + override_dirname`` for a multirun job with overrides outside the run's name, else ``""``. It is one
    folder name: a ``/`` or ``\\`` in an override's value (``vae.init=results/a/vae.pt``), which would nest the
    job's run folder, is written ``%2F`` / ``%5C``, as in a URL."""
    if mode != RunMode.MULTIRUN or not override_dirname:
        return ""
    return "__" + override_dirname.replace("/", "%2F").replace("\\", "%5C")


def sweep_group(mode: RunMode | None, sweep_dir: str) -> str | None:
    """The wandb group of a multirun job: its sweep's directory; ``None`` for a single run."""
    return str(sweep_dir) if mode == RunMode.MULTIRUN else None


ERROR_FILE = "error.txt"  # a failed multirun job's one line, for the study driver
VAE_FOLDER = Path(__file__).resolve().parent / "vae"  # the recipes' frozen VAEs (recipes/vae/<name>.pt)


def recipe_vae(name: str) -> str:
    """``${vaenav_vae:<name>}`` in a recipe: the path of the frozen VAE ``recipes/vae/<name>.pt``, in a source
    checkout and in an installed package alike (the wheel ships the folder as ``torchrl_vaenav/recipes/vae``)."""
    path = VAE_FOLDER / f"{name}.pt"
    if not path.is_file():
        shipped = sorted(p.stem for p in VAE_FOLDER.glob("*.pt"))
        raise ValueError(f"vaenav_vae: no frozen VAE {name!r} in {VAE_FOLDER}; accepted: {shipped}")
    return str(path)


def unnamed_keys(*name_keys: str) -> list[str]:
    """``${vaenav_unnamed_keys:seed,model,recipe}``: the keys a multirun job's folder name leaves out, Hydra's
    ``override_dirname.exclude_keys``: those already in the run's name (``name_keys``), then the keys of
    :data:`~torchrl_vaenav.config.NOT_LEARNING` that leave the run the same run (resume, device, ...)."""
    return list(dict.fromkeys([*name_keys, *(key for key, same_run in NOT_LEARNING.items() if same_run)]))


def register_schema() -> None:
    """The typed schema (``train_schema``, which train.yaml's defaults list starts from, so a wrong type or an
    unknown field fails at composition and ``--help`` shows every field) and the resolvers train.yaml uses."""
    ConfigStore.instance().store(name="train_schema", node=TrainConfig)
    OmegaConf.register_new_resolver("vaenav_job_suffix", job_suffix, replace=True)
    OmegaConf.register_new_resolver("vaenav_sweep_group", sweep_group, replace=True)
    OmegaConf.register_new_resolver("vaenav_vae", recipe_vae, replace=True)
    OmegaConf.register_new_resolver("vaenav_unnamed_keys", unnamed_keys, replace=True)


def with_schema(task):
    """Register again where the task runs: launchers such as submitit unpickle it in a fresh process."""

    @functools.wraps(task)
    def run(cfg: DictConfig):
        register_schema()
        return task(cfg)

    return run


register_schema()


def to_config(cfg: DictConfig) -> TrainConfig:
    """Hydra's config, checked against the typed :class:`TrainConfig` schema."""
    schema = OmegaConf.structured(TrainConfig)
    data = OmegaConf.to_container(cfg, resolve=True)
    data.pop("preset", None)
    merged = OmegaConf.merge(schema, data)
    return validate(OmegaConf.to_object(merged))


def in_multirun() -> bool:
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def record_error(config: TrainConfig | None, message: str) -> None:
    """In a multirun (the study driver's lanes), a failed job's one line goes to its run's ``error.txt``."""
    if config is not None and in_multirun():
        Path(config.output_dir).mkdir(parents=True, exist_ok=True)
        write_text_atomic(Path(config.output_dir) / ERROR_FILE, message + "\n")


def fail(config: TrainConfig | None, message: str) -> None:
    """One line on stderr, then exit 2; in a multirun an exception instead, which ends this job only (Hydra's
    sweep runs the other jobs and reports it at the end)."""
    print(f"error: {message}", file=sys.stderr)
    record_error(config, message)
    if in_multirun():
        raise RuntimeError(message)
    sys.exit(2)


def fly_finished(config: TrainConfig) -> None:
    """A finished run (``result.json``) resumed: no training; fly the test and check flights its plan lacks.

    The run's ``config.json`` then records the plan it was flown under, so the report judges it by that plan. Only
    the ``eval`` and ``plan`` sections (and the keys that change no learning) may differ from the run's own: a
    finished run resumed with another learning configuration or budget is refused (``CheckpointError``), for its
    checkpoints would be reported as runs of a recipe that did not train them.
    """
    out = Path(config.output_dir)
    saved = _saved_config(out)
    changed = resume_changes(saved, config) if saved is not None else []
    if saved is not None and saved.get("collector", {}).get("total_frames") != config.collector.total_frames:
        frames = saved.get("collector", {}).get("total_frames")
        changed.append(f"collector.total_frames: {frames!r} -> {config.collector.total_frames!r}")
    if changed:
        raise CheckpointError(
            f"{out} finished under another configuration ({'; '.join(changed)}): a finished run may be flown under "
            "another eval or plan section only; to train it longer, start a copy with the study driver's extend=, "
            "or choose another output_dir"
        )
    print(f"{out}: finished already (result.json); flying the test and check flights it lacks")
    if config.eval.final_flights:
        fly_plan(
            out,
            config.plan,
            flights=config.eval.final_flights,
            progress=config.progress,
            say=print,
            workers=config.eval.final_workers,
        )
        fly_check(out, config.plan, progress=config.progress, say=print, workers=config.eval.final_workers)
    plan = config.to_dict()["plan"]
    if saved is not None and saved.get("plan") != plan:
        write_json_atomic(out / "config.json", {**saved, "plan": plan})
        print(f"{out}/config.json: the plan recorded is now {config.plan.recipe}'s, the one just flown")


def _saved_config(out: Path) -> dict | None:
    """A finished run's ``config.json``, or ``None`` where it has none (a run of an older version)."""
    import json

    path = out / "config.json"
    if not path.is_file():
        return None
    try:
        saved = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path} is unreadable or not valid JSON ({err})") from None
    if not isinstance(saved, dict):
        raise CheckpointError(f"{path} holds a JSON {type(saved).__name__}, expected an object")
    return saved


@hydra.main(config_path="config", config_name="train", version_base="1.3")
@with_schema
def main(cfg: DictConfig) -> None:
    config = None
    try:
        config = to_config(cfg)
        (Path(config.output_dir) / ERROR_FILE).unlink(missing_ok=True)
        if config.resume and (Path(config.output_dir) / "result.json").is_file():
            return fly_finished(config)
        result = train(config)
    except (FileExistsError, CheckpointError, FloatingPointError) as err:
        fail(config, str(err))
    except Exception as err:  # before training: omegaconf's type errors and validate's ValueError, one line
        if config is not None:  # during training: the traceback, and the job's error.txt in a multirun
            record_error(config, f"{type(err).__name__}: {error_line(err)}")
            raise
        fail(None, error_line(err))
    c, t = result.counters, result.timing
    print(
        f"\n{config.model.name}: {c.frames} env frames, {c.flights} flights, {c.td3_updates} TD3 updates, "
        f"{c.vae_updates} VAE updates, {c.train_seconds / 60:.1f} min of training"
        f"{' (interrupted: checkpoint saved)' if result.interrupted else ''}"
    )
    print(
        f"time: collect {t.collect:.0f} s, TD3 {t.td3:.0f} s, VAE {t.vae:.0f} s, refresh {t.refresh:.0f} s, "
        f"eval {t.eval:.0f} s, checkpoints {t.checkpoint:.0f} s"
    )
    for stem, summary in (result.test or {}).items():
        print(flight_summary_line(summary, title=f"test flights of {config.plan.checkpoint}.pt on {stem}"))
    print(f"run directory: {Path(config.output_dir).resolve()}")
    print(result.disk_line())
    if result.interrupted:  # the study driver takes a result.json as "this run is finished": none here
        return
    # written last and atomically
    # counters.best_eval: best.pt's score, null while no evaluation scored; best_eval: the evaluation that chose it
    write_json_atomic(
        Path(config.output_dir) / "result.json",
        {
            "counters": counters_record(c),
            "timing": vars(t),
            "last_eval": result.last_eval,
            "best_eval": result.best_eval,
        },
        default=str,
    )


if __name__ == "__main__":
    main()
