"""Fuzz soak: sim (realtime) + controller + record under test_fuzz_ros's hostile inputs,
at a low rate, for minutes; figures at the end (issue #15).

    python bench/fuzz_soak.py                       # 10 min at 50 inputs/s
    python bench/fuzz_soak.py --minutes 2 --rate 200 --seed 7

The inputs are fuzz_inputs' (every class, every subscribed topic, every listed
parameter, the services), sent from a node in this process; ``--seed`` or
``HOPPER_FUZZ_SEED`` replays a run.  Prints: inputs per class, each node's exit code
and uptime, the /odom rate per minute (states received), the faults each node's
/diagnostics counted, each node's RSS per minute, and the bag check (rosbags' Reader
and the ROS2_JAZZY typestore on every message).  A benchmark: it prints figures and
exits non-zero only if a node died or the bag does not read back, never on timing.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "test")]

import fuzz_inputs as fz  # noqa: E402
from soak import rss_kib  # noqa: E402  (bench/soak.py, beside this script)

from hopper_sim.app import launcher  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    import subprocess

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=50.0, help="inputs per second (outside bursts)")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--domain", type=int, default=78)
    ap.add_argument("--out", default="", help="work directory (default: a temp dir)")
    a = ap.parse_args(argv)
    if a.seed is not None:
        os.environ["HOPPER_FUZZ_SEED"] = str(a.seed)
    rng, seed = fz.make_rng()
    print(f"fuzz seed {seed} (--seed {seed} replays this run)", flush=True)
    work = Path(a.out or tempfile.mkdtemp(prefix="hopper_fuzz_soak_"))
    work.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [
        p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
    env = launcher.ros_env(a.domain)
    args = {"controller": ["-p", "wait_for_subscribers:=0"],
            "sim": ["-p", "mode:=realtime", "-p", "start_delay:=0.2"],
            "record": ["-p", f"bag:={work / 'bag'}"]}
    kids: dict[str, launcher.Child] = {}
    for name, extra in args.items():
        with open(work / f"{name}.log", "w") as out:
            p = subprocess.Popen([sys.executable, "-m", "hopper_sim.app.cli", name, "--ros-args",
                                  *extra], env=env, stdout=out, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, preexec_fn=launcher._pdeathsig)
        kids[name] = launcher.Child(name, p)

    import rclpy
    from rclpy.experimental import EventsExecutor
    from test_fuzz_ros import Watch
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=a.domain)
    node = rclpy.create_node("fuzz_soak", context=ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    code = 1
    try:
        def codes() -> dict:
            launcher.reap(kids)
            return {n: k.code for n, k in kids.items()}

        w: Watch | None = None
        driver = fz.Driver(node, ex, newest_stamp=lambda: w.newest,
                           sim_time=lambda: max(w.newest, 0) / 1e9,
                           odom_since=lambda t: w.odom_since(t), codes=codes)
        w = Watch(node, driver.own)
        end = time.monotonic() + 60
        while not (driver.ready() and len(w.odom_ns) > 500) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        if not driver.ready():
            print(f"nodes not up: {codes()}; logs in {work}")
            return 1
        params = {n: driver.list_params(n) for n in fz.NODES}
        n_total = int(a.minutes * 60 * a.rate)
        stream_p = [fz.param_inputs(rng, n, ps) for n, ps in params.items()]
        n_param = sum(map(len, stream_p))
        inputs = fz.interleave(rng, fz.topic_inputs(rng, max(n_total - n_param, n_total // 2)),
                               *stream_p)
        print(f"{len(inputs)} inputs over ~{a.minutes:g} min", flush=True)
        t0 = time.monotonic()
        per_minute: list[dict] = []
        mark = [t0, 0]   # (start of this minute, odom count then)

        def progress(_i: int) -> None:
            now = time.monotonic()
            if now - mark[0] >= 60.0:
                odom = len(w.odom_wall)
                per_minute.append({
                    "minute": len(per_minute) + 1,
                    "odom_per_s": round((odom - mark[1]) / (now - mark[0]), 1),
                    "rss_mib": {n: round((rss_kib(k.proc.pid) or 0) / 1024, 1)
                                for n, k in kids.items() if k.code is None},
                    "alive": [n for n, c in codes().items() if c is None]})
                print(f"  minute {per_minute[-1]['minute']}: {per_minute[-1]}", flush=True)
                mark[:] = [now, odom]
        sent = driver.send(inputs, gap=1.0 / a.rate, on_progress=progress)
        t_send = time.monotonic() - t0
        # the figures after the run: one more second of /odom, the diagnostics
        n0 = len(w.odom_wall)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        odom_after = len(w.odom_wall) - n0
        end = time.monotonic() + 2.5
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        final = codes()
        faults = {n: {k: v for k, v in kv.items()
                      if k.startswith(("fault", "rx ", "param", "callback", "bad_", "unreadable",
                                       "dropped"))}
                  for n, (_, _, kv) in w.diag.items()}
        rss = {n: round((rss_kib(k.proc.pid) or 0) / 1024, 1) for n, k in kids.items()
               if k.code is None}
        launcher.stop(kids, ["record"], sigint_wait=15.0)
        bag = {"record_exit": kids["record"].code}
        try:
            from rosbags.rosbag2 import Reader
            store, n, bad = fz.typestore(), 0, Counter()
            with Reader(work / "bag") as reader:
                for conn, _, data in reader.messages():
                    n += 1
                    try:
                        store.deserialize_cdr(data, conn.msgtype)
                    except Exception:
                        bad[conn.topic] += 1
            bag.update(messages=n, unreadable=dict(bad))
        except Exception as exc:
            bag["error"] = f"{type(exc).__name__}: {exc}"
        report = {
            "seed": seed, "rate": a.rate, "sent_s": round(t_send, 1),
            "inputs_per_class": dict(sent.per_class), "not_sent_node_down": dict(sent.skipped),
            "rmw_refused": dict(sent.unsendable),
            "exit_codes": final,
            "uptime_s": {n: round((time.monotonic() if k.code is None else k.started + k.wall_s)
                                  - k.started, 1) for n, k in kids.items()},
            "deaths": {n: (c, [x.describe() for x in last[-3:]])
                       for n, (c, last) in sent.deaths.items()},
            "odom_per_minute": per_minute, "odom_in_the_second_after": odom_after,
            "nonfinite_from_nodes": len(w.nonfinite),
            "params_accepted_that_must_be_refused": len(sent.param_accepted),
            "hold_misbehaved": [what for _, what in sent.misbehaved],
            "diagnostics": faults, "rss_mib_end": rss, "bag": bag}
        print(json.dumps(report, indent=1, default=str))
        (work / "fuzz_soak.json").write_text(json.dumps(report, indent=1, default=str))
        died = any(c is not None for n, c in final.items() if n != "record") or \
            bag.get("record_exit") != 0
        code = 1 if died or bag.get("error") or bag.get("unreadable") else 0
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        launcher.stop(kids, list(kids), sigint_wait=5.0, sigterm_wait=2.0)
    return code


if __name__ == "__main__":
    sys.exit(main())
