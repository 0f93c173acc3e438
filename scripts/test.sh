#!/usr/bin/env bash
# The test suite: lint, pytest (the unit tests, then the notebooks at small budgets), and the strict docs
# build. Extra arguments go to the unit-test pytest call (e.g. `bash scripts/test.sh -k metrics`).
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
ruff check .
ruff format --check . || { echo "run 'ruff format .' to fix the formatting above" >&2; exit 1; }
# every test, the slow ones too (-m ""), in one test worker per core and one more (at most 4; many tests wait on
# the processes they start), one torch thread each; the slow tests start first (tests/conftest.py) and the Ray
# tests share one worker. The quick loop, `python -m pytest`, skips the slow ones
workers="$(python -c 'import os; print(min(len(os.sched_getaffinity(0)) + 1, 4))')"
OMP_NUM_THREADS=1 python -m pytest -q -m "" -n "$workers" --dist loadgroup "$@"
# the notebooks run top to bottom with a few hundred frames; their run folders go to a scratch directory
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
VAENAV_NOTEBOOK_FRAMES=400 VAENAV_NOTEBOOK_FLIGHTS=2 VAENAV_RUNS="$scratch" \
  python -m pytest -q --nbmake notebooks -p no:cacheprovider
# no --quiet: it drops the warnings before --strict counts them, and a warning must fail the build
NO_MKDOCS_2_WARNING=1 mkdocs build --strict --site-dir "$scratch/site"
