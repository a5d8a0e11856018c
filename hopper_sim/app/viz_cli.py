"""``hopper urdf``: the robot model (URDF) of a params file or scenario.

(``hopper viz``, the Foxglove WebSocket server, is a node: hopper_sim.app.nodes_cli.)"""
from __future__ import annotations

import argparse
import sys


def cmd_urdf(args: argparse.Namespace) -> int:
    from hopper_sim.app.args import parse_sets
    from hopper_sim.model import urdf
    from hopper_sim.model.params import ParameterError, default_config_dir
    from hopper_sim.run.scenario import ScenarioError, load
    source = args.source or str(default_config_dir() / "hopper.yaml")
    try:
        text = urdf.robot_urdf(load(source, parse_sets(args.set)).sim)
    except (ScenarioError, ParameterError) as exc:
        print(f"hopper urdf: {exc}", file=sys.stderr)
        return 2
    if args.output:
        with open(args.output, "w") as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    return 0


def add_subcommands(sub) -> None:
    u = sub.add_parser("urdf", help="print (or write) the robot model's URDF")
    u.add_argument("source", nargs="?", help="params file or scenario (default: "
                   "config/hopper.yaml)")
    u.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a model parameter, e.g. model.r2=0.5")
    u.add_argument("-o", "--output", help="write to this file instead of stdout")
    u.set_defaults(func=cmd_urdf)
