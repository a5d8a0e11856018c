"""``hopper``: the command line for pip users (ROS users get the same nodes via ros2 run).

    hopper run SCENARIO_OR_PARAMS [--duration T] [--bag OUT] [--set k=v ...]
    hopper bench [--duration 80] [--ros | --batch]
"""
from __future__ import annotations

import argparse
import sys

from hopper_sim.app.args import analyze_after, parse_sets


def cmd_run(args: argparse.Namespace) -> int:
    from hopper_sim.model.params import ParameterError
    from hopper_sim.run import metrics, runner
    from hopper_sim.run.scenario import ScenarioError, load
    try:
        sc = load(args.scenario, parse_sets(args.set))
    except (ScenarioError, ParameterError) as exc:
        print(f"hopper run: {exc}", file=sys.stderr)
        return 2
    if args.duration is not None:
        if not args.duration > 0:
            print("hopper run: --duration must be > 0", file=sys.stderr)
            return 2
        sc.duration = args.duration
        sc.schedule = [e for e in sc.schedule if e.t <= sc.duration]
    if not args.quiet:
        print(f"running {sc.name}: {sc.description} ({sc.duration:g} s)", flush=True)
    result = runner.run(sc, open_loop=args.open_loop)
    rtf = sc.duration / result.wall_s if result.wall_s > 0 else float("inf")
    if args.bag:
        import time
        t0 = time.perf_counter()
        n = runner.write_bag(result, args.bag, storage=args.storage)
        if not args.quiet:
            print(f"wrote {n} messages to {args.bag} ({args.storage}) in "
                  f"{time.perf_counter() - t0:.2f} s")
    if not args.quiet:
        print(f"simulated {sc.duration:g} s in {result.wall_s:.2f} s ({rtf:.0f}x real time)")
        hop_list = result.hops()
        plats = []
        for kind in ("speed", "height"):
            plats += metrics.plateaus(hop_list, result.setpoints, sc.duration, kind)
        print(metrics.format_report(hop_list, plats))
    if args.analyze:
        if not args.bag:
            print("hopper run: --analyze needs --bag", file=sys.stderr)
            return 2
        return analyze_after(args.bag, args.quiet)
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from hopper_sim.app.bench import main as bench_main
    return bench_main(duration=args.duration, ros=args.ros, batch=args.batch)


def cmd_bag_repair(args: argparse.Namespace) -> int:
    from hopper_sim.run.bagrepair import repair
    from hopper_sim.run.errors import BagError
    try:
        report = repair(args.bag, out=args.out, storage=args.storage)
    except BagError as exc:
        print(f"hopper bag-repair: {exc}", file=sys.stderr)
        return 2
    print(report.summary())
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hopper", description="Raibert's planar one-legged "
                                 "hopper: simulation, control, ROS 2 nodes.")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scenario (or a params file) headless")
    r.add_argument("scenario", help="scenario name (fig10) or YAML file (scenario or params)")
    r.add_argument("--duration", type=float, help="override the scenario duration [s]")
    r.add_argument("--bag", help="write the run to this rosbag2 directory")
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
    b.add_argument("--duration", type=float, default=80.0)
    b.add_argument("--ros", action="store_true", help="benchmark the ROS node suite")
    b.add_argument("--batch", action="store_true",
                   help="benchmark the batch engine (hopper-seconds per wall second) on a "
                        "Method 2 grid against the single closed loop, with its accuracy")
    b.set_defaults(func=cmd_bench)
    rp = sub.add_parser("bag-repair", help="rebuild a readable rosbag2 from a damaged one")
    rp.add_argument("bag", help="bag directory or storage file")
    rp.add_argument("--out", help="write here instead of repairing in place")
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
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
