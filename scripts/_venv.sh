# Sourced by run.sh and test.sh: create or reuse .venv and install the project into it.
# The install is redone only when pyproject.toml changes (its hash is kept in .venv/.stamp).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3.11}"
command -v "$PY" >/dev/null 2>&1 || PY=python3
"$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' || {
  echo "torchrl_vaenav needs Python 3.11; $PY is $("$PY" --version 2>&1). Set PYTHON=/path/to/python3.11." >&2
  exit 2
}
if [ ! -x "$VENV/bin/python" ]; then
  echo "creating $VENV" >&2
  "$PY" -m venv "$VENV"
fi
STAMP="$(sha256sum "$ROOT/pyproject.toml" | cut -d' ' -f1)-${EXTRAS:-dev,docs,notebooks}"
if [ "$(cat "$VENV/.stamp" 2>/dev/null)" != "$STAMP" ]; then
  echo "installing torchrl_vaenav[${EXTRAS:-dev,docs,notebooks}] into $VENV (first time: a few minutes)" >&2
  "$VENV/bin/python" -m pip install --quiet --upgrade pip 2>&1 | grep -v "^WARNING: Location" >&2 || true
  "$VENV/bin/python" -m pip install --quiet -e "$ROOT[${EXTRAS:-dev,docs,notebooks}]" 2>&1 | grep -v "^WARNING: Location" >&2 || true
  "$VENV/bin/python" -c "import torchrl_vaenav, torchrl, pybullet" || { echo "install failed" >&2; exit 1; }
  echo "$STAMP" > "$VENV/.stamp"
fi
export PATH="$VENV/bin:$PATH"
cd "$ROOT"
