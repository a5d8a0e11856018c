"""``hopper``: the command line for pip users (ROS users get the same nodes via ros2 run).

    hopper run SCENARIO_OR_PARAMS [--duration T] [--bag OUT] [--set k=v ...] [--analyze]
    hopper bench [--duration 80 | --ros | --batch]
    hopper bag-repair BAG [--out NEW]
    hopper [--debug] <command> ...       (all commands: hopper --help)

Every command goes through hopper_sim.app.errors.run_command: a mistake is one
line ``hopper <cmd>: <what> (<how to fix>)`` and exit 2, found before any long
work; Ctrl-C is exit 130; a bug is one line and a logged traceback (exit 3).
"""
from __future__ import annotations

import argparse
import sys

from hopper_sim.app import errors
from hopper_sim.app.args import analyze_after, parse_sets
from hopper_sim.app.errors import Parser, UsageError, unknown_options


def cmd_run(args: argparse.Namespace) -> int:
    from hopper_sim.run.scenario import load
    # every check before the run starts: a mistake costs nothing, writes nothing
    sets = parse_sets(args.set)
    errors.duration(args.duration)
    if args.analyze and not args.bag:
        raise UsageError("--analyze needs --bag: the analysis reads the bag",
                         "add --bag OUT, e.g. --bag runs/fig10")
    if args.bag:
        errors.new_path(args.bag, "--bag")
    sc = load(args.scenario, sets)
    if args.duration is not None:
        sc.duration = args.duration
        sc.schedule = [e for e in sc.schedule if e.t <= sc.duration]
    tally, messages, diverged = _stream_run(sc, args)
    wall = tally.wall_s
    rtf = sc.duration / wall if wall > 0 else float("inf")
    if not args.quiet:
        if args.bag:
            print(f"wrote {messages} messages to {args.bag} ({args.storage})")
        print(f"simulated {sc.duration:g} s in {wall:.2f} s ({rtf:.0f}x real time)")
        print(run_table(tally))
    if diverged is not None:
        # a result of these parameters, after the run started: said, exit 1
        print(f"hopper run: {str(diverged).split('; last good state')[0]} (stiffer or faster "
              "parameters need more integrator.substeps)", file=sys.stderr)
        return errors.EXIT_NO
    if args.analyze:
        return analyze_after(args.bag, args.quiet)
    return 0


def run_table(tally) -> str:
    """The one metrics table (analysis.report.format_metrics) of a streamed run."""
    from hopper_sim.analysis.report import format_metrics, plateau_table
    plats = plateau_table(tally.hops, tally.setpoints, tally.t_first, tally.t_last)
    return format_metrics(tally.hops, plats, tally.fall, tally.last_good)


def _stream_run(sc, args: argparse.Namespace):
    """Run ``sc`` chunk by chunk into the tally (and the bag): memory is one chunk.  A
    first Ctrl-C stops at the next chunk, the bag is closed readable, exit 130.  Returns
    (tally, messages written, the SimulationDiverged that ended the run or None)."""
    from hopper_sim.app.progress import bar
    from hopper_sim.physics.sim import SimulationDiverged
    from hopper_sim.run import runner
    tally = runner.Tally()
    writer = None
    diverged = None
    rate = sc.sim.integrator.rate_hz
    with errors.deferred_interrupt() as check, \
            bar(sc.duration, f"hopper run {sc.name}", "s", args.quiet) as progress:
        if not args.quiet:   # said once Ctrl-C is ours: from here on it closes what is open
            print(f"running {sc.name}: {sc.description} ({sc.duration:g} s)", flush=True)
        if args.bag:
            from hopper_sim.run.bag import RecordingWriter, run_metadata
            # as write_recording would write the whole run (test_streaming checks it)
            writer = RecordingWriter(args.bag, args.storage, with_controller=not args.open_loop,
                                     sim=sc.sim, custom=run_metadata(sc))
        try:
            for chunk in runner.stream(sc, open_loop=args.open_loop):
                if writer is not None:
                    writer.write_chunk(chunk)
                tally.feed(chunk)
                progress.update(chunk.n / rate)
                check()
        except (KeyboardInterrupt, SimulationDiverged) as exc:
            if writer is not None:
                writer.close()       # what was written is a whole bag: keep it readable
                how = "interrupted" if isinstance(exc, KeyboardInterrupt) else "stopped"
                when = f"at t = {tally.t_last:.3f} s" if tally.n else "before the first chunk"
                print(f"hopper run: {how} {when}; {args.bag} holds the run until then "
                      f"({writer.message_count} messages)", file=sys.stderr, flush=True)
            if not isinstance(exc, SimulationDiverged):
                raise
            diverged = exc
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
        if writer is not None:
            writer.close()
    return tally, writer.message_count if writer is not None else 0, diverged


def cmd_bench(args: argparse.Namespace) -> int:
    from hopper_sim.app.bench import main as bench_main
    if args.ros and args.batch:
        raise UsageError("--ros and --batch are two benchmarks", "run one, then the other")
    if (args.ros or args.batch) and args.duration is not None:
        raise UsageError(f"--duration does not apply to {'--ros' if args.ros else '--batch'} "
                         "(that benchmark has its own runs)", "drop --duration")
    duration = errors.duration(args.duration) or 80.0
    return bench_main(duration=duration, ros=args.ros, batch=args.batch)


def cmd_bag_repair(args: argparse.Namespace) -> int:
    from hopper_sim.run.bagrepair import repair
    errors.existing_path(args.bag, "bag")
    if args.out:
        errors.new_path(args.out, "--out")
    report = repair(args.bag, out=args.out, storage=args.storage)
    print(report.summary())
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="hopper", description="Raibert's planar one-legged hopper: simulation, "
                "control, ROS 2 nodes.", epilog="exit status: 0 done, 1 the result says no, "
                "2 usage error, 3 internal error (traceback logged), 130 interrupted")
    ap.add_argument("--debug", action="store_true",
                    help="show the traceback of an internal error (else logged to a file)")
    sub = ap.add_subparsers(dest="command", required=True, metavar="command")
    r = sub.add_parser("run", help="run a scenario (or a params file) headless")
    r.add_argument("scenario", help="scenario name (fig10) or YAML file (scenario or params)")
    r.add_argument("--duration", type=float, help="override the scenario duration [s]")
    r.add_argument("--bag", help="write the run to this rosbag2 directory (must not exist)")
    r.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    r.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a parameter for this run, e.g. control.K1=0.25")
    r.add_argument("--open-loop", action="store_true",
                   help="no controller: zero hip torque, actuator held (the placeholder)")
    r.add_argument("--analyze", action="store_true",
                   help="then analyse the bag into plots and metrics (hopper analyze)")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=cmd_run)
    b = sub.add_parser("bench", help="print speed and accuracy figures")
    b.add_argument("--duration", type=float, help="seconds of fig5 to time (default 80)")
    b.add_argument("--ros", action="store_true", help="benchmark the ROS node suite")
    b.add_argument("--batch", action="store_true",
                   help="benchmark the batch engine (hopper-seconds per wall second) on a "
                        "Method 2 grid against the single closed loop, with its accuracy")
    b.set_defaults(func=cmd_bench)
    rp = sub.add_parser("bag-repair", help="rebuild a readable rosbag2 from a damaged one")
    rp.add_argument("bag", help="bag directory or storage file")
    rp.add_argument("--out", help="write here instead of repairing in place (must not exist)")
    rp.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    rp.set_defaults(func=cmd_bag_repair)
    # The ROS node suite (sim, controller, teleop, record, launch), the bag analysis
    # (analyze, compare), the stability analysis, the sweeps and the Foxglove viewer
    # register their own subcommands.
    from hopper_sim.app import analyze, nodes_cli, stability_cli, sweep_cli, viz_cli
    nodes_cli.add_subcommands(sub)
    analyze.add_subcommands(sub)
    stability_cli.add_subcommands(sub)
    sweep_cli.add_subcommands(sub)
    viz_cli.add_subcommands(sub)
    add_debug_flags(sub)
    return ap


def add_debug_flags(sub: argparse._SubParsersAction) -> None:
    """``--debug`` after the command too (``hopper run fig10 --debug``); SUPPRESS keeps a
    subcommand's default from hiding ``hopper --debug run``."""
    for p in sub.choices.values():
        if "-" in p.prefix_chars and "--debug" not in p._option_string_actions:
            p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                           help="show the traceback of an internal error")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extras = parser.parse_known_args(argv)
    if extras:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        print(f"hopper {args.command}: {unknown_options(sub.choices[args.command], extras)}",
              file=sys.stderr)
        return errors.EXIT_USAGE
    return errors.run_command(args.command, lambda: args.func(args), debug=args.debug)


if __name__ == "__main__":
    sys.exit(main())
