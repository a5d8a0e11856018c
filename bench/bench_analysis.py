"""Benchmark hopper_sim.analysis on the 80 s, 1 kHz fig5 run (560k messages).

Run: python bench/bench_analysis.py [--bag DIR] [--scenario fig5] [--storage mcap]
                                    [--animate] [--keep]

The bag is made first by ``hopper run`` in a subprocess (not timed, and its
memory is not this process's), then analysed here stage by stage as
``hopper analyze BAG --figures all`` does: load (scan + decode + events),
metrics, every figure (PNG), index.html.  Prints wall time per stage, the
total, and the peak RSS of this process (resource.getrusage).  Budget: <= 10 s
and <= 500 MB for fig5 with all figures.  ``hopper analyze`` end to end
(a fresh interpreter, imports included) is timed as well.
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BUDGET_S = 10.0
BUDGET_MB = 500.0


def peak_rss_mb() -> float:
    # ru_maxrss is in KiB on Linux (bytes on macOS)
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / (1024 * 1024) if sys.platform == "darwin" else r / 1024


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bag", help="analyse this bag instead of making one")
    ap.add_argument("--scenario", default="fig5")
    ap.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    ap.add_argument("--animate", action="store_true", help="also time the GIF (12 s window)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary bag and output")
    args = ap.parse_args()

    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    tmp = Path(tempfile.mkdtemp(prefix="bench_analysis_"))
    try:
        if args.bag:
            bag = Path(args.bag)
        else:
            bag = tmp / args.scenario
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "hopper_sim.app.cli", "run", args.scenario,
                            "--bag", str(bag), "--storage", args.storage, "--quiet"],
                           check=True, env=env, cwd=ROOT)
            print(f"made {bag} ({args.scenario}, {args.storage}) in "
                  f"{time.perf_counter() - t0:.1f} s (not timed below)")
        size = sum(p.stat().st_size for p in bag.rglob("*") if p.is_file()) if bag.is_dir() \
            else bag.stat().st_size
        out = tmp / "analysis"
        rss0 = peak_rss_mb()
        stages: list[tuple[str, float]] = []

        def stage(name: str, t_start: float) -> float:
            now = time.perf_counter()
            stages.append((name, now - t_start))
            return now

        t_all = t = time.perf_counter()
        import matplotlib  # noqa: F401  (import cost is part of a real analysis)

        from hopper_sim.analysis import figures, load_run, report
        from hopper_sim.analysis.derived import load_model
        t = stage("imports (numpy, rosbags, matplotlib)", t)
        run = load_run(bag)
        t = stage(f"load_run: {run.message_count} messages -> {run.n} ticks + events", t)
        model = load_model()
        rep = report.build(run, model)
        report.write_outputs(rep, out)
        t = stage(f"metrics: {len(rep.hops)} hops, {len(rep.plateaus)} plateaus, csv + json",
                  t)
        names = figures.FIGURES    # every figure, whether or not it suits the run
        files = {}
        for name in names:
            files.update(figures.make_figures(run, out, [name], model))
            t = stage(f"figure {name}", t)
        report.write_html(rep, out, files)
        t = stage("index.html", t)
        total = time.perf_counter() - t_all
        peak = peak_rss_mb()
        anim = None
        if args.animate:
            t = time.perf_counter()
            figures.animate(run, out / "animation", model, float(run.t[0]), float(run.t[0]) + 12)
            anim = time.perf_counter() - t

        t = time.perf_counter()
        cli = subprocess.run([sys.executable, "-m", "hopper_sim.app.cli", "analyze", str(bag),
                              "--out", str(tmp / "cli"), "--figures", "all", "--quiet"],
                             env=env, cwd=ROOT)
        cli_s = time.perf_counter() - t

        print(f"\nanalysis of {bag} ({size / 1e6:.0f} MB on disk, "
              f"{run.duration:.0f} s of sim time):")
        w = max(len(n) for n, _ in stages)
        for name, sec in stages:
            print(f"  {name:<{w}s}  {sec:7.3f} s")
        print(f"  {'total (all ' + str(len(names)) + ' figures)':<{w}s}  {total:7.3f} s   "
              f"(budget {BUDGET_S:g} s: {'OK' if total <= BUDGET_S else 'OVER'})")
        print(f"  peak RSS {peak:.0f} MB (before analysis {rss0:.0f} MB; budget "
              f"{BUDGET_MB:g} MB: {'OK' if peak <= BUDGET_MB else 'OVER'})")
        print(f"  hopper analyze --figures all, end to end: {cli_s:.2f} s "
              f"(exit {cli.returncode})")
        if anim is not None:
            print(f"  animation (12 s at 20 fps, GIF): {anim:.2f} s (not in the budget)")
        return 0 if total <= BUDGET_S and peak <= BUDGET_MB and cli.returncode == 0 else 1
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
