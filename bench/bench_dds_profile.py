"""Benchmark the suite's Fast DDS profile (config/fastdds.xml) against Fast DDS's defaults.

Run: python bench/bench_dds_profile.py [--pairs 3] [--duration 10] [--mode realtime]
                                       [--baseline FILE]

Interleaved pairs of fig10 ``hopper launch`` runs with a recorder, one with the suite's
profile (config/fastdds.xml, hopper launch's default) and one with the baseline: a user
profile that sets nothing (so Fast DDS's defaults: a heartbeat every 3 s), or
``--baseline FILE`` (another profile: an earlier version of the suite's, say), the order
alternating.  Per run: the launch's wall time end to end, the speed, the round trip, the
ticks stepped on the previous command, the CPU of each node (seconds of CPU per second
of the launch, start-up included) and the bag's states; then the medians.  A run that
fails stops it with its nodes' last log lines (bench_ros._run).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

EMPTY = ('<?xml version="1.0" encoding="UTF-8" ?>\n'
         '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0, help="sim seconds a run")
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="realtime")
    ap.add_argument("--domain-id", type=int, default=95)
    ap.add_argument("--baseline", default="", metavar="FILE",
                    help="the profile to compare with (default: one that sets nothing)")
    a = ap.parse_args()
    from hopper_sim.app import bench_ros, system
    runs: dict[str, list[dict]] = {"profile": [], "baseline": []}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        (tmp / "empty.xml").write_text(EMPTY)
        profiles = {"profile": system.dds_profile_file(),
                    "baseline": str(Path(a.baseline).resolve()) if a.baseline else
                    str(tmp / "empty.xml")}
        for i in range(a.pairs):
            for kind in (("profile", "baseline") if i % 2 == 0 else ("baseline", "profile")):
                # the nodes inherit it (launcher.ros_env); bench_ros._run restores both
                env = {system.DDS_PROFILE_VAR: profiles[kind],
                       "ROS_DOMAIN_ID": str(a.domain_id)}
                t0 = time.monotonic()
                res, counts = bench_ros._run(tmp, f"{kind}{i}", a.mode, a.duration, env)
                st = res.sim_stats
                wall = time.monotonic() - t0
                row = {"wall": wall, "rtf": st["rtf"],
                       "p50": st["rtt"]["p50_ms"], "p99": st["rtt"]["p99_ms"],
                       "stale": st["stale_commands"], "bag": counts.get("/joint_states", 0),
                       "states": st["states"],
                       "cpu": {n: node.cpu_s / wall for n, node in res.nodes.items()}}
                runs[kind].append(row)
                print(f"pair {i + 1} {kind:<8}: launch {row['wall']:.2f} s, {row['rtf']:.2f}x, "
                      f"round trip p50 {row['p50']:.3f} ms p99 {row['p99']:.3f} ms, "
                      f"{row['stale']} ticks on the previous command, bag {row['bag']} of "
                      f"{row['states']} states; CPU "
                      + ", ".join(f"{n} {100 * c:.0f}%" for n, c in row["cpu"].items()),
                      flush=True)
    for kind, rows in runs.items():
        med = {k: statistics.median(r[k] for r in rows) for k in ("wall", "rtf", "p99", "stale")}
        print(f"{kind:<8} medians: launch {med['wall']:.2f} s, {med['rtf']:.2f}x, round trip "
              f"p99 {med['p99']:.3f} ms, {med['stale']:g} ticks on the previous command; CPU "
              + ", ".join(f"{n} {100 * statistics.median(r['cpu'][n] for r in rows):.0f}%"
                          for n in rows[0]["cpu"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
