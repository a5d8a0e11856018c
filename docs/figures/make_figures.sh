#!/usr/bin/env bash
# Regenerate the README figures in docs/figures/ from fresh scenario runs.
#   bash docs/figures/make_figures.sh            (PYTHON=... to pick the interpreter)
# Each figure is `hopper run SCEN --bag B` then `hopper analyze B` (or `hopper compare`);
# the PNGs keep the paper's figure numbers in their names.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
PY=${PYTHON:-python3}
OUT=docs/figures
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
hopper() { PYTHONPATH=. "$PY" -m hopper_sim.app.cli "$@"; }

for s in fig2 fig5 fig6 fig7 fig10 fig11 fig12 fig13; do
  hopper run "$s" --bag "$TMP/$s" --quiet
  hopper analyze "$TMP/$s" --out "$TMP/$s.out" --quiet
done
cp "$TMP/fig2.out/vertical.png"    "$OUT/fig02_vertical.png"
cp "$TMP/fig2.out/phase.png"       "$OUT/fig03_phase.png"
cp "$TMP/fig2.out/energy.png"      "$OUT/fig04_energy.png"
cp "$TMP/fig5.out/vertical.png"    "$OUT/fig05_vertical.png"
for s in fig6 fig7 fig10 fig11 fig13; do
  n=${s#fig}; cp "$TMP/$s.out/horizontal.png" "$OUT/fig$(printf %02d "$n")_horizontal.png"
done
cp "$TMP/fig12.out/cartoon.png"    "$OUT/fig12_cartoon.png"
hopper compare "$TMP/fig11" "$TMP/fig13" --labels "Method 2 (fig11),Method 3 (fig13)" \
  --out "$TMP/cmp" --quiet
cp "$TMP/cmp/compare_horizontal.png" "$OUT/compare_method2_vs_method3.png"
hopper analyze "$TMP/fig12" --out "$TMP/anim" --figures cartoon --animate --window 6:10 \
  --quiet
cp "$TMP/anim/animation.gif"       "$OUT/fig12_animation.gif"
hopper sweep docs/sweeps/fig10_k1_speed.yaml --out "$TMP/sweep" --workers 2
cp "$TMP/sweep/speed_error.png"    "$OUT/sweep_fig10_speed_error.png"
cp "$TMP/sweep/max_abs_theta2.png" "$OUT/sweep_fig10_max_abs_theta2.png"
ls -la "$OUT"
