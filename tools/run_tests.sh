#!/usr/bin/env bash
# Set up (or reuse) the venv, then run the whole test suite.
#
# Two passes: the tests without DDS (not marked `ros`) on every core with
# pytest-xdist -- they are CPU-bound and independent, and their first one compiles
# the numba caches the nodes load -- then the DDS tests one at a time, since they
# time their runs on the wall clock and need the cores to themselves.
# Extra arguments go to one serial pytest run instead, e.g.
# `bash tools/run_tests.sh -k packaging`.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${HOPPER_VENV:-$ROOT/.venv}"

bash "$ROOT/tools/setup_venv.sh"

cd "$ROOT"
# pytest's exit 5 (no tests collected) is a failure here too: a pass that finds no
# test is a broken marker or path, not a green run
run_pytest() {
  local rc=0
  "$VENV/bin/python" -m pytest -q "$@" || rc=$?
  if [[ $rc -eq 5 ]]; then
    echo "run_tests: pytest collected no tests ($*); treating that as a failure" >&2
    rc=1
  fi
  return "$rc"
}

if [[ $# -gt 0 ]]; then
  run_pytest --durations=20 test "$@"
  exit
fi
rc=0
run_pytest -n "${HOPPER_TEST_WORKERS:-auto}" -m "not ros" --durations=10 test || rc=$?
run_pytest -p no:xdist -m ros --durations=20 test || rc=$?
exit "$rc"
