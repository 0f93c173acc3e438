#!/usr/bin/env bash
# The test suite: lint, then pytest. Extra arguments go to pytest.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
ruff check .
ruff format --check . || { echo "run 'ruff format .' to fix the formatting above" >&2; exit 1; }
python -m pytest -q "$@"
