"""``hopper analyze`` and ``hopper compare`` (added to hopper_sim.app.cli by add_subcommands).

    hopper analyze BAG [--out DIR] [--figures all|fig2,fig3,...] [--svg] [--animate]
                       [--params FILE_OR_SCENARIO] [--window T0:T1] [--fps N] [--quiet]
    hopper compare BAG_A BAG_B [--out DIR] [--labels A,B] [--svg] [--params ...]

Progress goes to stderr (a bar on a terminal), the metric tables to stdout.  Exit
status 2 for a bag that cannot be analysed or an option that does not fit it (the
message names why; checked before anything is written), 0 otherwise.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path
from typing import Any

from hopper_sim.app import errors
from hopper_sim.app.errors import UsageError
from hopper_sim.app.progress import bar


class Progress:
    """Timestamped progress lines on stderr (silent with --quiet); on a terminal, a bar
    with ETA for the figures and the animation frames (hopper_sim.app.progress)."""

    def __init__(self, quiet: bool = False, prefix: str = "hopper") -> None:
        self.quiet = quiet
        self.prefix = prefix
        self.t0 = time.perf_counter()
        self._bar: Any = None
        self._held: list[str] | None = None

    def hold(self) -> None:
        """Keep the lines until :meth:`release` (dropped if a mistake is found first: the
        error is then the first line)."""
        self._held = []

    def release(self) -> None:
        held, self._held = self._held or [], None
        for line in held:
            print(line, file=sys.stderr, flush=True)

    def warn(self, line: str) -> None:
        """A warning: shown even with --quiet (held like the progress lines)."""
        if self._held is not None:
            self._held.append(line)
        else:
            print(line, file=sys.stderr, flush=True)

    def __call__(self, msg: str) -> None:
        if self.quiet:
            return
        line = f"[{time.perf_counter() - self.t0:6.2f} s] {self.prefix}: {msg}"
        if self._held is not None:
            self._held.append(line)
        elif self._bar is not None:
            self._bar.write(line)
        else:
            print(line, file=sys.stderr, flush=True)

    def steps(self, total: int, desc: str) -> Any:
        """A bar over ``total`` steps (use as a context manager; ``step()`` advances it)."""
        self._bar = bar(total, f"{self.prefix} {desc}", "", self.quiet)
        return self._bar

    def step(self, msg: str) -> None:
        self(msg)
        if self._bar is not None:
            self._bar.update(1)

    def frames(self, k: int, n: int) -> None:
        if self.quiet:
            return
        if self._bar is None:
            self._bar = bar(n, f"{self.prefix} animation", "frames")
        self._bar.update(1)
        if not sys.stderr.isatty() and (k == n or k % max(n // 10, 1) == 0):
            self(f"animation frame {k}/{n}")
        if k == n:
            self.done()

    def done(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _number(text: str, option: str, whole: str) -> float:
    from hopper_sim.model import yamlio
    try:
        value = yamlio.load(text, option)
    except yamlio.YAMLSyntaxError:
        value = None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value:
        raise UsageError(f"{option} {whole}: {text!r} is not a number of seconds",
                         "e.g. --window 2:8")
    return float(value)


def _window(text: str | None) -> tuple[float | None, float | None]:
    """``T0:T1`` (either may be left out) -> (t0, t1) [s]."""
    if not text:
        return None, None
    a, sep, b = text.partition(":")
    if not sep:
        raise UsageError(f"--window {text}: expected T0:T1 [s]", "e.g. --window 2:8, or 2: "
                         "for from 2 s on")
    t0 = _number(a, "--window", text) if a.strip() else None
    t1 = _number(b, "--window", text) if b.strip() else None
    if t0 is not None and t1 is not None and not t1 > t0:
        raise UsageError(f"--window {text}: the end must come after the start",
                         f"e.g. --window {t0:g}:{t0 + 10:g}")
    return t0, t1


def check_window(text: str, t0: float | None, t1: float | None, run: Any) -> None:
    """A window must overlap the bag's time span (and hold two samples to draw)."""
    first, last = float(run.t[0]), float(run.t[-1])
    lo = first if t0 is None else t0
    hi = last if t1 is None else t1
    sl = run.window(lo, hi)
    if sl.stop - sl.start < 2:
        raise UsageError(f"--window {text}: outside the bag, which spans t = {first:.3f} .. "
                         f"{last:.3f} s", f"e.g. --window {first:g}:{min(last, first + 12):g}")


def _load(bag: str, progress: Progress) -> Any:
    from hopper_sim.analysis.load import load_run
    from hopper_sim.run.errors import TruncatedBagWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedBagWarning)
        run = load_run(bag, progress=progress)
    for w in caught:
        progress.warn(f"warning: {w.message}")
    progress(f"loaded {run.n} ticks, t = {run.t[0]:.3f} .. {run.t[-1]:.3f} s")
    return run


def default_out(bag: str | Path) -> Path:
    """BAG_analysis beside the bag (``runs/fig10`` -> ``runs/fig10_analysis``)."""
    p = Path(str(bag).rstrip("/"))
    if p.suffix in (".mcap", ".db3"):
        p = p.with_suffix("")
    return p.with_name(p.name + "_analysis")


def _control(params: str | None) -> Any:
    """The fall limits' ControllerParams: of ``--params`` (a scenario or a params file),
    else of config/hopper.yaml, else the defaults."""
    from hopper_control.params import ControllerParams
    from hopper_sim.model.params import default_config_dir
    from hopper_sim.run.scenario import load, load_params
    if params is not None:
        return load(params).control
    default = default_config_dir() / "hopper.yaml"
    return load_params(default)[1] if default.exists() else ControllerParams()


def _user_value_error(option: str, exc: ValueError) -> UsageError:
    return UsageError(f"{option}: {exc}", "see hopper analyze --help")


def cmd_analyze(args: argparse.Namespace) -> int:
    from hopper_sim.analysis import figures, report
    from hopper_sim.analysis.derived import load_model

    # everything the bag is not needed for, before it is read
    errors.existing_path(args.bag, "bag")
    if args.window is not None and not args.animate:
        raise UsageError(f"--window {args.window} sets the animation's span",
                         "add --animate, or drop --window")
    if args.fps is not None and not args.animate:
        raise UsageError(f"--fps {args.fps:g} sets the animation's rate",
                         "add --animate, or drop --fps")
    fps = 20.0 if args.fps is None else args.fps
    if not 0.0 < fps <= 100.0:
        raise UsageError(f"--fps {fps:g}: frames per second must be in (0, 100]",
                         "e.g. --fps 20")
    t0, t1 = _window(args.window)
    try:
        if args.figures != "all":
            figures.resolve_names(args.figures)
    except ValueError as exc:
        raise _user_value_error("--figures", exc) from None
    if args.params is not None and not Path(args.params).exists():
        from hopper_sim.run.scenario import resolve
        resolve(args.params)     # a scenario name, or the error listing them
    try:
        model = load_model(args.params)
        control = _control(args.params)
    except ValueError as exc:
        raise _user_value_error("--params", exc) from None
    out = Path(args.out) if args.out else default_out(args.bag)
    errors.output_dir(out, "--out")

    progress = Progress(args.quiet, "analyze")
    progress.hold()
    run = _load(args.bag, progress)
    names = figures.resolve_names(args.figures, run)
    if args.animate and args.window is not None:
        check_window(args.window, t0, t1, run)
    progress.release()
    rep = report.build(run, model, control)
    report.write_outputs(rep, out)
    progress("metrics written (hops.csv, plateaus.csv, metrics.json)")
    with progress.steps(len(names), "figures"):
        figs = figures.make_figures(run, out, names, model, svg=args.svg,
                                    progress=progress.step)
    progress.done()
    extra = []
    if args.animate:
        if t1 is None and t0 is None and run.duration > 12.0:
            t0 = float(run.t[0])
            t1 = t0 + 12.0
            progress("animating the first 12 s (use --window T0:T1 for another span)")
        extra = figures.animate(run, out / "animation", model, t0, t1, fps=fps,
                                progress=progress.frames)
        progress.done()
    page = report.write_html(rep, out, figs, extra)
    progress(f"wrote {page}")
    if not args.quiet:
        print(report.format_table(rep))
    elif rep.fall is not None:
        print(report.describe_fall(rep.fall, rep.last_good))
        print(f"\noutput: {out}/ (index.html, {', '.join(f'{n}.png' for n in figs)}"
              f"{', ' + ', '.join(p.name for p in extra) if extra else ''}, hops.csv, "
              "plateaus.csv, metrics.json)")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from hopper_sim.analysis.compare import compare
    from hopper_sim.analysis.derived import load_model

    errors.existing_path(args.bag_a, "bag")
    errors.existing_path(args.bag_b, "bag")
    labels = None
    if args.labels:
        parts = args.labels.split(",")
        if len(parts) != 2 or not all(p.strip() for p in parts):
            raise UsageError(f"--labels {args.labels}: expected two names A,B",
                             "e.g. --labels method2,method3")
        labels = (parts[0].strip(), parts[1].strip())
    try:
        model = load_model(args.params)
    except ValueError as exc:
        raise UsageError(f"--params: {exc}", "see hopper compare --help") from None
    if args.out:
        errors.output_dir(args.out, "--out")
    progress = Progress(args.quiet, "compare")
    a = _load(args.bag_a, progress)
    b = _load(args.bag_b, progress)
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
    a.add_argument("--fps", type=float, help="animation frames per second (default 20)")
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
    ap = errors.Parser(prog="hopper")
    add_subcommands(ap.add_subparsers(dest="command", required=True))
    args = ap.parse_args(argv)
    return errors.run_command(args.command, lambda: args.func(args))


if __name__ == "__main__":
    sys.exit(main())
