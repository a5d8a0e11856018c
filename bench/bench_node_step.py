"""Benchmark the sim's and the controller's work per lockstep step, without DDS's transport.

Run: python bench/bench_node_step.py [--steps 10000] [--profile]

Both nodes in one process, their callbacks wired by hand, every publish to no
subscriber, against the DDS floor's eight bare publishes a step measured in the same
run (hopper_sim.app.node_step; ``hopper bench --ros`` prints the same line).
--profile adds the top functions by own time.
"""
from __future__ import annotations

import argparse
import pstats
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args()
    from hopper_sim.app import node_step
    with tempfile.TemporaryDirectory() as tmp:
        prof = str(Path(tmp) / "node_step.prof") if a.profile else ""
        print(node_step.report(node_step.measure(a.steps, prof)))
        if prof:
            pstats.Stats(prof).sort_stats("tottime").print_stats(20)
    return 0


if __name__ == "__main__":
    sys.exit(main())
