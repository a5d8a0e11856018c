"""Benchmark hopper_sim.run.bag: an 80 s synthetic run at 1 kHz, written as mcap and sqlite3.

Run: python bench/bench_bag.py [--seconds 80] [--repeat 1]
Prints messages written, wall seconds, us/message and MB on disk per storage,
plus the floor set by rosbags' own Writer.write for the same message count.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import deque
from itertools import cycle
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hopper_sim.run import bag
from hopper_sim.run.bag import write_recording
from hopper_sim.run.rundata import Run


def synthetic_recording(seconds: float, rate: int = 1000, seed: int = 0) -> Run:
    """Smooth-ish hopping-like signals with controller arrays and a few setpoints."""
    n = int(round(seconds * rate))
    rng = np.random.default_rng(seed)
    t = np.arange(n) * (1.0 / rate)
    ph = 2 * np.pi * 1.5 * t
    arr = {name: np.sin(ph * (1 + 0.1 * i)) + 0.01 * rng.standard_normal(n)
           for i, name in enumerate(("x0", "y0", "theta1", "theta2", "w", "dx0", "dy0",
                                     "dtheta1", "dtheta2", "dw", "chi", "dchi", "x2", "y2",
                                     "dx2", "dy2", "tau", "F_K", "Fx", "Fy", "cmd_tau", "cmd_chi"))}
    contact = (arr["y0"] < 0).astype(np.uint8)
    phase = (np.floor(ph / (np.pi / 2)) % 4).astype(np.uint8)
    setpoints = [(1.0, "speed", 0.5), (2.0, "height", 0.9), (seconds / 2, "position", 2.0)]
    return Run(t=t, contact=contact, phase=phase, setpoints=setpoints, **arr)


def dir_mb(path: Path) -> float:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 1e6


def writer_floor(path: Path, storage: str, count: int, topics: int) -> float:
    """Seconds rosbags' Writer.write alone needs for `count` prebuilt 100-byte messages."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    data = [bytes(100)] * count
    stamps = np.repeat(np.arange(count // topics + 1, dtype=np.int64) * 1_000_000, topics)
    stamps_list = stamps[:count].tolist()
    with Writer(path, version=Writer.VERSION_LATEST, storage_plugin=plugin) as w:
        conns = [w.add_connection(f"/t{i}", "std_msgs/msg/UInt8", typestore=bag.TYPESTORE)
                 for i in range(topics)]
        t0 = time.perf_counter()
        deque(map(w.write, cycle(conns), stamps_list, data), maxlen=0)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=80.0)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()

    t0 = time.perf_counter()
    rec = synthetic_recording(args.seconds)
    print(f"synthetic recording: {len(rec.t)} ticks ({time.perf_counter() - t0:.2f} s to build)")
    # the wire codecs are built on import: the timing is the steady-state cost
    with tempfile.TemporaryDirectory() as tmp:
        for storage in ("mcap", "sqlite3"):
            for r in range(args.repeat):
                out = Path(tmp) / f"{storage}_{r}"
                t0 = time.perf_counter()
                count = write_recording(out, rec, storage=storage)
                dt = time.perf_counter() - t0
                print(f"{storage:8s} messages={count}  seconds={dt:.3f}  "
                      f"us/message={dt / count * 1e6:.2f}  MB={dir_mb(out):.1f}")
            floor = writer_floor(Path(tmp) / f"{storage}_floor", storage, count, 7)
            print(f"{storage:8s} rosbags Writer.write alone, same count: {floor:.3f} s "
                  f"({floor / count * 1e6:.2f} us/message)")


if __name__ == "__main__":
    main()
