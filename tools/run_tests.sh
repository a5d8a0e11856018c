#!/usr/bin/env bash
# Set up (or reuse) the venv, then run the whole test suite.
# Extra arguments go to pytest, e.g. `bash tools/run_tests.sh -k packaging`.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${HOPPER_VENV:-$ROOT/.venv}"

bash "$ROOT/tools/setup_venv.sh"

cd "$ROOT"
rc=0
"$VENV/bin/python" -m pytest -q --durations=20 test "$@" || rc=$?
if [[ $rc -eq 5 ]]; then
  echo "run_tests: pytest collected no tests; treating that as a failure" >&2
  exit 1
fi
exit "$rc"
