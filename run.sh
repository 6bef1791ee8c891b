#!/usr/bin/env bash
# bcijax's one entry point. It sets itself up on first use (a virtual environment in .venv with the
# pinned dependencies from pyproject.toml; redone when pyproject.toml changes), then:
#   ./run.sh              runs every registered study at its default size (figures and tables in ./out)
#   ./run.sh test         runs the linter and the whole test suite (extra arguments go to pytest)
#   ./run.sh bench        runs the benchmarks in benchmarks/
#   ./run.sh ARGS...      runs the bcijax command line, e.g. ./run.sh study list
# It works from any folder: the set-up, the tests and the benchmarks run in the repository, and the bcijax
# command line in the folder it was started from, so that its file arguments and ./out are the user's.
set -euo pipefail
here=$PWD
cd "$(dirname "$0")"
repo=$PWD

find_python() {
  for candidate in "${PYTHON:-}" python3.13 python3.12 python3.11 python3; do
    [ -n "$candidate" ] || continue
    if command -v "$candidate" >/dev/null 2>&1 &&
      "$candidate" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' 2>/dev/null; then
      echo "$candidate"
      return 0
    fi
  done
  echo "run.sh: bcijax needs Python 3.11 or newer (set PYTHON=/path/to/python3.11)" >&2
  return 1
}

VENV=$repo/.venv
stamp=$(cksum pyproject.toml | cut -d' ' -f1)
if [ ! -x "$VENV/bin/python" ] || [ "$(cat "$VENV/.bcijax-stamp" 2>/dev/null)" != "$stamp" ]; then
  python=$(find_python)
  echo "run.sh: setting up $VENV with $($python --version) (first run downloads the pinned packages)" >&2
  rm -rf "$VENV"
  "$python" -m venv "$VENV"
  "$VENV/bin/python" -m pip install --quiet --upgrade pip
  "$VENV/bin/python" -m pip install --quiet -e ".[test]"
  echo "$stamp" >"$VENV/.bcijax-stamp"
fi

case "${1:-}" in
"")
  cd "$here"
  exec "$VENV/bin/bcijax" study all
  ;;
test)
  shift
  "$VENV/bin/ruff" check .
  "$VENV/bin/ruff" format --check .
  exec "$VENV/bin/python" -m pytest "$@"
  ;;
bench)
  shift
  # the peers the IK benchmark compares against (mink, pink, daqp), installed on first use
  "$VENV/bin/python" -c "import mink, pink" 2>/dev/null || "$VENV/bin/python" -m pip install --quiet -e ".[test,peers]"
  for script in benchmarks/bench_*.py; do "$VENV/bin/python" "$script" "$@"; done
  ;;
*)
  cd "$here"
  exec "$VENV/bin/bcijax" "$@"
  ;;
esac
