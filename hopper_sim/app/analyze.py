"""``hopper analyze`` and ``hopper compare`` (added to hopper_sim.app.cli by add_subcommands).

    hopper analyze BAG [--out DIR] [--figures all|fig2,fig3,...] [--svg] [--animate]
                       [--params FILE_OR_SCENARIO] [--window T0:T1] [--fps N] [--quiet]
    hopper compare BAG_A BAG_B [--out DIR] [--labels A,B] [--svg] [--params ...]

Progress goes to stderr, the metric tables to stdout.  Exit status 2 for a bag
that cannot be analysed (the message names why), 0 otherwise.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path
from typing import Any


class Progress:
    """Timestamped progress lines on stderr (silent with --quiet)."""

    def __init__(self, quiet: bool = False, prefix: str = "hopper") -> None:
        self.quiet = quiet
        self.prefix = prefix
        self.t0 = time.perf_counter()
        self._tty = sys.stderr.isatty()

    def __call__(self, msg: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self.t0:6.2f} s] {self.prefix}: {msg}",
                  file=sys.stderr, flush=True)

    def frames(self, k: int, n: int) -> None:
        if self.quiet:
            return
        if self._tty:
            end = "\n" if k == n else ""
            print(f"\r[{time.perf_counter() - self.t0:6.2f} s] {self.prefix}: animation frame "
                  f"{k}/{n}", end=end, file=sys.stderr, flush=True)
        elif k == n or k % max(n // 10, 1) == 0:
            self(f"animation frame {k}/{n}")


def _window(text: str | None) -> tuple[float | None, float | None]:
    if not text:
        return None, None
    a, sep, b = text.partition(":")
    if not sep:
        raise SystemExit(f"--window expects T0:T1, got {text!r}")
    return (float(a) if a else None), (float(b) if b else None)


def _load(bag: str, progress: Progress) -> Any:
    from hopper_sim.analysis.load import load_run
    from hopper_sim.run.errors import TruncatedBagWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedBagWarning)
        run = load_run(bag, progress=progress)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    progress(f"loaded {run.n} ticks, t = {run.t[0]:.3f} .. {run.t[-1]:.3f} s")
    return run


def default_out(bag: str | Path) -> Path:
    """BAG_analysis beside the bag (``runs/fig10`` -> ``runs/fig10_analysis``)."""
    p = Path(str(bag).rstrip("/"))
    if p.suffix in (".mcap", ".db3"):
        p = p.with_suffix("")
    return p.with_name(p.name + "_analysis")


def cmd_analyze(args: argparse.Namespace) -> int:
    from hopper_sim.analysis import figures, report
    from hopper_sim.analysis.derived import load_model
    from hopper_sim.run.errors import BagError

    progress = Progress(args.quiet, "analyze")
    try:
        run = _load(args.bag, progress)
        names = figures.resolve_names(args.figures, run)
        model = load_model(args.params)
    except (BagError, ValueError) as exc:
        print(f"hopper analyze: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else default_out(args.bag)
    rep = report.build(run, model)
    report.write_outputs(rep, out)
    progress("metrics written (hops.csv, plateaus.csv, metrics.json)")
    figs = figures.make_figures(run, out, names, model, svg=args.svg, progress=progress)
    extra = []
    if args.animate:
        t0, t1 = _window(args.window)
        if t1 is None and t0 is None and run.duration > 12.0:
            t0 = float(run.t[0])
            t1 = t0 + 12.0
            progress("animating the first 12 s (use --window T0:T1 for another span)")
        extra = figures.animate(run, out / "animation", model, t0, t1, fps=args.fps,
                                progress=progress.frames)
    page = report.write_html(rep, out, figs, extra)
    progress(f"wrote {page}")
    if not args.quiet:
        print(report.format_table(rep))
        print(f"\noutput: {out}/ (index.html, {', '.join(f'{n}.png' for n in figs)}"
              f"{', ' + ', '.join(p.name for p in extra) if extra else ''}, hops.csv, "
              "plateaus.csv, metrics.json)")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from hopper_sim.analysis.compare import compare
    from hopper_sim.analysis.derived import load_model
    from hopper_sim.run.errors import BagError

    progress = Progress(args.quiet, "compare")
    try:
        a = _load(args.bag_a, progress)
        b = _load(args.bag_b, progress)
        model = load_model(args.params)
    except (BagError, ValueError) as exc:
        print(f"hopper compare: {exc}", file=sys.stderr)
        return 2
    labels = None
    if args.labels:
        parts = args.labels.split(",")
        if len(parts) != 2:
            print("hopper compare: --labels expects A,B", file=sys.stderr)
            return 2
        labels = (parts[0].strip(), parts[1].strip())
    name_a = Path(str(args.bag_a).rstrip("/")).name
    name_b = Path(str(args.bag_b).rstrip("/")).name
    out = Path(args.out) if args.out else Path(f"compare_{name_a}_{name_b}")
    files = compare(a, b, out, labels, model, svg=args.svg, progress=progress)
    progress(f"wrote {files['html']}")
    if not args.quiet:
        print(files["text"].read_text())
        print(f"\noutput: {out}/ (compare.html, compare_horizontal.png, compare_vertical.png, "
              "compare.json, compare.txt)")
    return 0


def add_subcommands(sub: Any) -> None:
    """Add ``analyze`` and ``compare`` to the ``hopper`` command's subparsers."""
    a = sub.add_parser("analyze", help="figures and metrics of a recorded bag",
                       description="Plot the paper's figures from a bag (rosbag2 directory, "
                                   ".mcap or .db3; also recorded with ros2 bag record, or cut "
                                   "short) and report metrics per hop and setpoint plateau.")
    a.add_argument("bag", help="rosbag2 directory or storage file")
    a.add_argument("--out", help="output directory (default: BAG_analysis)")
    a.add_argument("--figures", default="all",
                   help="all, or a comma list of vertical, phase, energy, horizontal, cartoon "
                        "or the paper's fig2 fig3 fig4 fig5 fig6 fig7 fig10 fig11 fig12 fig13")
    a.add_argument("--svg", action="store_true", help="also write SVG")
    a.add_argument("--animate", action="store_true",
                   help="also write animation.gif (and .mp4 if ffmpeg exists)")
    a.add_argument("--window", help="animation span T0:T1 [s] (default: first 12 s)")
    a.add_argument("--fps", type=float, default=20.0, help="animation frames per second")
    a.add_argument("--params", help="model parameters for energies: a ROS params file or a "
                                    "scenario (default: config/hopper.yaml)")
    a.add_argument("--quiet", action="store_true", help="no progress, no tables")
    a.set_defaults(func=cmd_analyze)
    c = sub.add_parser("compare", help="overlay two recorded runs",
                       description="Overlay two runs (e.g. Method 2 vs Method 3) and compare "
                                   "their plateau metrics.")
    c.add_argument("bag_a")
    c.add_argument("bag_b")
    c.add_argument("--out", help="output directory (default: compare_A_B)")
    c.add_argument("--labels", help="names for the two runs, A,B")
    c.add_argument("--svg", action="store_true")
    c.add_argument("--params", help="model parameters (as for analyze)")
    c.add_argument("--quiet", action="store_true")
    c.set_defaults(func=cmd_compare)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m hopper_sim.app.analyze analyze BAG``)."""
    ap = argparse.ArgumentParser(prog="hopper")
    add_subcommands(ap.add_subparsers(dest="command", required=True))
    args = ap.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
