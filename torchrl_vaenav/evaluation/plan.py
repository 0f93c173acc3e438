"""A run's test flights: one function flies a recipe's evaluation plan, for ``train()``'s end, the study driver and
``recipes/evaluate.py`` alike, with one seed set and one set of file names.

A plan (:class:`~torchrl_vaenav.plan_config.PlanConfig`) names the test corridors (``train``, ``rearranged``,
``random-<N>``, ranges such as ``random-5001..5010``), their flights where they differ from ``eval.final_flights``
(``plan.flights``), the checkpoint its figures read (``latest.pt`` into ``<run>/eval/``, ``best.pt`` into
``<run>/eval_best/``) and the first test flight's seed. Each corridor is written as ``<stem>.md``, ``<stem>.csv``,
``<stem>.records.json`` (every flight) and, when some flight failed, ``<stem>.ends.png``. The plan's check corridors
(``plan.check``, validation-side: they decide screens) are flown by :func:`fly_check` with the same checkpoint and
seeds into ``<run>/check/`` (no figures: there are fifty of them).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from torchrl_vaenav.checkpoint import write_text_atomic
from torchrl_vaenav.evaluation.compare import comparison_markdown, write_comparison_csv
from torchrl_vaenav.evaluation.flights import fly_policy
from torchrl_vaenav.evaluation.metrics import summarise
from torchrl_vaenav.evaluation.records import FlightRecord, records_from_json, records_to_json
from torchrl_vaenav.plan_config import PlanConfig, check_corridors, corridor_layout, corridor_of, plan_flights

CHECKPOINT_FILES = {"latest": "latest.pt", "best": "best.pt"}  # plan.checkpoint -> the file flown
EVAL_FOLDERS = {"latest": "eval", "best": "eval_best"}  # plan.checkpoint -> where its flights are written
CHECK_FOLDER = "check"  # where the plan's check corridors' flights are written (plan.checkpoint's file)


def policy_name(agent, path: str | Path) -> str:
    """A checkpoint's row name in the tables: ``stm (stm__0/latest.pt, 40000 frames)``."""
    path = Path(path)
    return f"{agent.config.model.name} ({path.parent.name}/{path.name}, {agent.frames} frames)"


def fly_corridor(agent, stem: str, seeds: Sequence[int], *, progress: bool = True, desc: str | None = None):
    """Fly a loaded agent (:func:`~torchrl_vaenav.agent_io.load_agent`) once per seed on the test corridor ``stem``
    (``train``, ``rearranged``, ``7-5-8``, ``random-1001``: see :func:`~torchrl_vaenav.plan_config.corridor_of`)."""
    layout, layout_seed = corridor_of(stem)
    env = agent.make_env(seed=seeds[0] if seeds else 0, layout=layout, layout_seed=layout_seed)
    try:
        return fly_policy(env, agent.actor, seeds, progress=progress, desc=desc or f"{stem} test flights")
    finally:
        env.close()


def write_corridor(
    results: Mapping[str, Sequence[FlightRecord]], out: str | Path, stem: str, *, figure: bool = True
) -> str:
    """Write one corridor's flights of one or more policies: ``<out>/<stem>.md`` / ``.csv`` / ``.records.json``
    (and, with ``figure``, ``.ends.png`` when a flight failed). Returns the Markdown table."""
    from torchrl_vaenav.evaluation.figures import flight_ends_figure  # matplotlib: only when writing

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = comparison_markdown(results, title=f"{stem} layout")
    write_text_atomic(out / f"{stem}.md", table)
    write_comparison_csv(results, out / f"{stem}.csv")
    write_text_atomic(out / f"{stem}.records.json", records_to_json(dict(results)))
    if figure and any(not r.success for records in results.values() for r in records):
        flight_ends_figure(results, out / f"{stem}.ends.png", layout=corridor_layout(stem))
    return table


def _flown(path: Path, seeds: Sequence[int]) -> list[FlightRecord] | None:
    """The one policy's records in ``path`` when they are exactly the flights of ``seeds``, else ``None``."""
    if not path.is_file():
        return None
    try:
        results = records_from_json(path.read_text(), source=str(path))
    except ValueError:
        return None
    if len(results) != 1:
        return None
    records = next(iter(results.values()))
    return records if [r.seed for r in records] == list(seeds) else None


def fly_plan(
    run: str | Path,
    plan: PlanConfig,
    *,
    flights: int,
    progress: bool = True,
    say: Callable[[str], None] | None = None,
    workers: int = 1,
) -> dict[str, dict]:
    """Fly a finished run's test flights as its plan says: on each of ``plan.corridors`` (ranges written out)
    ``plan.flights``' count where it names the corridor, else ``flights`` (``eval.final_flights``), from seeds
    ``plan.seed``, ``plan.seed + 1``, ..., with the checkpoint ``plan.checkpoint`` names, written into
    ``<run>/eval/`` (latest.pt) or ``<run>/eval_best/`` (best.pt). A corridor whose records already hold exactly
    these flights is read, not flown again, so an interrupted evaluation resumes.

    ``workers`` > 1 flies up to that many corridors at once, each in a process of its own with one torch thread
    (``eval.final_workers``): the same flights, record for record, in about ``1 / workers`` of the time when the
    corridors are as long and at least as many as the workers (each process first imports and loads the pilot).

    Returns:
        ``{stem: summary}`` in the plan's order (:func:`~torchrl_vaenav.evaluation.summarise` of each corridor).

    Raises:
        CheckpointError: the checkpoint is missing or does not load.
        ValueError: ``flights`` or ``workers`` below 1.
    """
    for name, value in (("flights", flights), ("workers", workers)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    run = Path(run)
    counts = plan_flights(plan, flights)
    return _fly_corridors(run, plan, counts, run / EVAL_FOLDERS[plan.checkpoint], progress, say, workers, figure=True)


def fly_check(
    run: str | Path,
    plan: PlanConfig,
    *,
    progress: bool = True,
    say: Callable[[str], None] | None = None,
    workers: int = 1,
) -> dict[str, dict]:
    """Fly a finished run's check corridors (``plan.check``, validation-side), ``plan.check_flights`` each from
    seeds ``plan.seed``, ... with ``plan.checkpoint``'s file, into ``<run>/check/``; a corridor already flown is
    read, as in :func:`fly_plan`. ``{}`` for a plan without check corridors.

    Returns:
        ``{stem: summary}`` in the plan's order.

    Raises:
        CheckpointError: the checkpoint is missing or does not load.
        ValueError: ``workers`` below 1.
    """
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    run = Path(run)
    return _fly_corridors(run, plan, check_corridors(plan), run / CHECK_FOLDER, progress, say, workers, figure=False)


def _fly_corridors(run: Path, plan, counts: dict[str, int], out: Path, progress, say, workers, *, figure: bool):
    """Fly ``{stem: flights}`` from seed ``plan.seed`` with ``plan.checkpoint``'s file into ``out``, reading the
    corridors already flown: ``{stem: summary}``."""
    checkpoint = run / CHECKPOINT_FILES[plan.checkpoint]
    corridors = {stem: list(range(plan.seed, plan.seed + count)) for stem, count in counts.items()}
    flown = {stem: _flown(out / f"{stem}.records.json", seeds) for stem, seeds in corridors.items()}
    missing = {stem: seeds for stem, seeds in corridors.items() if flown[stem] is None}
    if missing:
        fly = _fly_in_processes if workers > 1 and len(missing) > 1 else _fly_here
        for stem, (name, records) in fly(checkpoint, missing, progress=progress, run=run.name, workers=workers):
            write_corridor({name: records}, out, stem, figure=figure)
            flown[stem] = records
    summaries = {}
    for stem, records in flown.items():
        summaries[stem] = summarise(records, len(records[0].layout))
        if say is not None:
            from torchrl_vaenav.evaluation.tables import flight_summary_line

            say(flight_summary_line(summaries[stem], title=f"{run.name} {checkpoint.name} on {stem}"))
    return summaries


def _fly_here(checkpoint: Path, missing: dict[str, list[int]], *, progress: bool, run: str, workers: int):
    """The missing corridors one after the other in this process: ``(stem, (policy name, records))``."""
    from torchrl_vaenav.agent_io import load_agent  # the env factory and models: only when flying

    agent = load_agent(checkpoint)
    name = policy_name(agent, checkpoint)
    for stem, seeds in missing.items():
        yield stem, (name, fly_corridor(agent, stem, seeds, progress=progress, desc=f"{run}: {stem}"))


def _fly_in_processes(checkpoint: Path, missing: dict[str, list[int]], *, progress: bool, run: str, workers: int):
    """The missing corridors in up to ``workers`` spawned processes, yielded as each finishes."""
    import concurrent.futures
    import multiprocessing

    from tqdm.auto import tqdm

    pool = concurrent.futures.ProcessPoolExecutor(
        max_workers=min(workers, len(missing)), mp_context=multiprocessing.get_context("spawn")
    )
    with pool, tqdm(total=len(missing), desc=f"{run}: test corridors", unit="corridor", disable=not progress) as bar:
        jobs = {pool.submit(_fly_job, str(checkpoint), stem, seeds): stem for stem, seeds in missing.items()}
        for job in concurrent.futures.as_completed(jobs):
            bar.update(1)
            yield jobs[job], job.result()


def _fly_job(checkpoint: str, stem: str, seeds: list[int]) -> tuple[str, list[FlightRecord]]:
    """One corridor's flights in a worker process of :func:`_fly_in_processes` (one torch thread: one core)."""
    import torch

    from torchrl_vaenav.agent_io import load_agent

    torch.set_num_threads(1)
    agent = load_agent(checkpoint)
    return policy_name(agent, checkpoint), fly_corridor(agent, stem, seeds, progress=False)
