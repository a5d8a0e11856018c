#!/usr/bin/env bash
# The main job: set up the venv, run the Fig. 11 scenario (Method 2 through
# 0 -> 1 -> 2 -> 0 m/s) through the ROS 2 node suite over real DDS (sim,
# controller, teleop in script mode and the recorder as separate processes,
# lockstep), leave the rosbag2, and analyse it into the paper's plots.
#   bash tools/demo.sh [SCENARIO] [OUT_DIR]
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${HOPPER_VENV:-$ROOT/.venv}"
SCENARIO="${1:-fig11}"
OUT="${2:-$ROOT/runs/demo}"

bash "$ROOT/tools/setup_venv.sh"
HOPPER="$VENV/bin/hopper"

rm -rf "$OUT"
mkdir -p "$OUT"
echo "demo: $SCENARIO through sim, controller, teleop and record over DDS (lockstep)"
"$HOPPER" launch "$SCENARIO" --mode lockstep --bag "$OUT/$SCENARIO"
echo "demo: analysing the bag"
"$HOPPER" analyze "$OUT/$SCENARIO" --out "$OUT/report"
echo "demo: bag in $OUT/$SCENARIO, plots and metrics in $OUT/report (open index.html)"
