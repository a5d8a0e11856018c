"""Soak: the four nodes in realtime at 1 kHz for 10 minutes; memory growth and health.

    python bench/soak.py                      # 600 s of fig2 (hopping in place), recorded
    python bench/soak.py --duration 120 --scenario fig11

Samples every node's resident memory (VmRSS from /proc) every ``--every`` seconds
and prints, per node, RSS after the warm-up (``--warmup`` s), at the end and the
growth from the first to the peak (target < 5 %), plus the exit codes, the sim's tick and
round-trip figures and whether any log holds a Python traceback.  A benchmark:
it prints figures and exits non-zero only if a node failed or a traceback was
logged, never on timing.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hopper_sim.app import launcher  # noqa: E402

NODES = ("sim", "controller", "teleop", "record")


def node_pids(domain: int) -> dict[str, int]:
    """Our nodes on this domain: python -m hopper_sim.app.cli NODE with ROS_DOMAIN_ID=domain."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
            env = (d / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"hopper_sim.app.cli" not in cmd or f"ROS_DOMAIN_ID={domain}".encode() not in env:
            continue
        i = cmd.index(b"hopper_sim.app.cli")
        if i + 1 < len(cmd) and cmd[i + 1].decode() in NODES:
            out[cmd[i + 1].decode()] = int(d.name)
    return out


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="fig2")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--warmup", type=float, default=60.0)
    ap.add_argument("--every", type=float, default=5.0)
    ap.add_argument("--domain", type=int, default=77)
    ap.add_argument("--out", default="", help="work directory (default: a temp dir)")
    a = ap.parse_args(argv)
    work = Path(a.out or tempfile.mkdtemp(prefix="hopper_soak_"))
    work.mkdir(parents=True, exist_ok=True)
    samples: dict[str, list[tuple[float, int]]] = {n: [] for n in NODES}
    done = threading.Event()
    t0 = time.monotonic()

    def sample() -> None:
        while not done.wait(a.every):
            for name, pid in node_pids(a.domain).items():
                kib = rss_kib(pid)
                if kib:
                    samples[name].append((time.monotonic() - t0, kib))

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    res = launcher.launch(a.scenario, str(work / "bag"), mode="realtime", duration=a.duration,
                          domain_id=a.domain, timeout=a.duration + 120, log_dir=str(work))
    done.set()
    th.join()
    tracebacks = [p.name for p in work.glob("*.log") if "Traceback" in p.read_text()]
    report = {"scenario": a.scenario, "duration_s": a.duration, "launch_code": res.code,
              "message": res.message, "exit_codes": {n: c.code for n, c in res.nodes.items()},
              "tracebacks_in": tracebacks, "memory": {}}
    for name, s in samples.items():
        warm = [k for t, k in s if t >= a.warmup + 5.0]  # + the ~5 s start-up
        if len(warm) >= 2:
            report["memory"][name] = {"rss_after_warmup_mib": warm[0] / 1024,
                                      "rss_end_mib": warm[-1] / 1024,
                                      "rss_max_mib": max(warm) / 1024,
                                      # to the peak: the last sample may be taken mid-shutdown
                                      "growth_pct": 100.0 * (max(warm) - warm[0]) / warm[0],
                                      "every_60s_mib": [round(k / 1024, 1) for t, k in s
                                                        if int(t / a.every) % max(
                                                            1, round(60 / a.every)) == 0]}
    st = res.sim_stats or {}
    report["sim"] = {k: st.get(k) for k in ("states", "rtf", "period", "rtt", "stale_commands",
                                            "catchup_ticks", "command_timeouts", "safe_ticks",
                                            "bad_commands")}
    print(json.dumps(report, indent=1, default=str))
    (work / "soak.json").write_text(json.dumps(report, indent=1, default=str))
    return 0 if res.code == 0 and not tracebacks else 1


if __name__ == "__main__":
    sys.exit(main())
