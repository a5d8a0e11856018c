#!/usr/bin/env bash
# Create or update the project's virtual environment (default: ./.venv).
#
# Installs the ROS 2 Jazzy Python wheels (rclpy with Fast DDS, the standard
# message packages, ament_index_python) and hopper_sim itself in editable mode
# with its test extra, so that `.venv/bin/hopper` is on PATH once the venv is
# activated and the tests import the working tree.
#
# Idempotent: a second run with unchanged packaging files only checks imports.
# Environment:
#   HOPPER_VENV    venv directory (default: <repo>/.venv)
#   HOPPER_PYTHON  interpreter used to create it (default: python3.11, else python3)
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${HOPPER_VENV:-$ROOT/.venv}"
PY="$VENV/bin/python"

if [[ -n "${HOPPER_PYTHON:-}" ]]; then
  BASE_PY="$HOPPER_PYTHON"
elif command -v python3.11 >/dev/null 2>&1; then
  BASE_PY=python3.11
else
  BASE_PY=python3
fi

# pip warns "Location 'file:///...' is ignored: it is neither a file nor a
# directory" for every package when the machine's pip config lists local
# index folders that lack that package. Harmless; drop just those lines.
quiet_pip() {
  "$PY" -m pip "$@" 2>&1 | { grep -v -e "is ignored: it is neither a file nor a directory" || true; }
}

# Anything that changes what gets installed invalidates the stamp.
stamp_of() {
  cat "$ROOT/setup.py" "$ROOT/setup.cfg" "$ROOT/tools/setup_venv.sh" | sha256sum | cut -d' ' -f1
}
STAMP_FILE="$VENV/.hopper_sim-installed"

imports_ok() {
  "$PY" -c "import rclpy, ament_index_python, std_msgs.msg, sensor_msgs.msg, nav_msgs.msg, \
geometry_msgs.msg, rosgraph_msgs.msg, visualization_msgs.msg, diagnostic_msgs.msg, std_srvs.srv, \
numpy, numba, rosbags, mcap, yaml, matplotlib, pytest, xdist, sympy, hypothesis, grimp, importlinter, \
setuptools, tqdm, dask, distributed, foxglove, yourdfpy, urdf_parser_py, websockets, \
hopper_sim, hopper_control" >/dev/null 2>&1
}

if [[ ! -x "$PY" ]] || ! "$PY" -c 'import sys; assert sys.version_info >= (3, 10)' >/dev/null 2>&1; then
  if [[ -e "$VENV" && ! -f "$VENV/pyvenv.cfg" ]]; then
    echo "setup_venv: $VENV exists and is not a venv; not touching it" >&2
    exit 1
  fi
  echo "setup_venv: creating $VENV with $BASE_PY"
  rm -rf "$VENV"
  "$BASE_PY" -m venv "$VENV"
fi

if [[ -f "$STAMP_FILE" && "$(cat "$STAMP_FILE")" == "$(stamp_of)" ]] && imports_ok; then
  echo "setup_venv: $VENV is up to date"
  exit 0
fi

echo "setup_venv: installing into $VENV (a first install takes about a minute and fills ~850 MB)"
rm -f "$STAMP_FILE"
# --use-pep517: pip builds a PEP 660 editable wheel and writes the console
# scripts to $VENV/bin. Without it an older pip may run the legacy
# `setup.py develop`, which obeys setup.cfg's [develop] script_dir and puts
# them in $VENV/lib/hopper_sim instead (the ROS layout, see setup.cfg).
# setuptools in the venv itself: test/test_packaging.py runs setup.py the way
# colcon does, with the interpreter's own setuptools.
quiet_pip install --quiet --progress-bar off --use-pep517 \
  'ros-jazzy-rclpy[fastrtps]' ros-jazzy-common-interfaces setuptools \
  -e "$ROOT[test,viz]"

if ! imports_ok; then
  echo "setup_venv: install finished but imports still fail:" >&2
  "$PY" -c "import rclpy, ament_index_python, hopper_sim, hopper_control, pytest" >&2 || true
  exit 1
fi
stamp_of >"$STAMP_FILE"
echo "setup_venv: done ($("$PY" -c 'import sys; print(sys.version.split()[0])'); hopper: $VENV/bin/hopper)"
