"""``hopper sim|controller|teleop|record|launch``: the nodes from the ``hopper`` command.

``hopper sim --ros-args -p mode:=lockstep`` is ``ros2 run hopper_sim sim --ros-args
-p mode:=lockstep``: everything after the node name goes to the node (ROS
arguments included).  ``hopper <node> -h`` lists the node's parameters.
"""
from __future__ import annotations

import importlib

NODES = {
    "sim": "the simulator: physics at 1 kHz, /clock, sensor topics",
    "controller": "the hopping controller: sensor topics + setpoints -> /hopper/command",
    "teleop": "setpoints from the keyboard, or a scenario's schedule (-p scenario:=fig10)",
    "record": "every hopper topic into a rosbag2 (-p bag:=OUT)",
    "viz": "serve the running hopper to Foxglove over WebSocket (-p port:=8765)",
}


def _run_node(args) -> int:
    module = importlib.import_module(f"hopper_sim.ros.{args.command}_node")
    return module.main([f"hopper-{args.command}", *args.node_args])


def add_subcommands(sub) -> None:
    for name, help_ in NODES.items():
        # '+' prefix: every '-x' argument (e.g. --ros-args) goes to the node untouched
        p = sub.add_parser(name, help=help_, prefix_chars="+", add_help=False)
        p.add_argument("node_args", nargs="*", help="node arguments, e.g. --ros-args -p k:=v")
        p.set_defaults(func=_run_node)
    from hopper_sim.app.launcher import add_parser
    add_parser(sub)
