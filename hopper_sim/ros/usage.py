"""The node commands' command line: ``--help`` with every parameter, and one-line errors.

``hopper sim|controller|teleop|record`` (and ``ros2 run hopper_sim <node>``) take only
ROS arguments: parameters are ``--ros-args -p name:=value`` or ``--ros-args
--params-file FILE``.  Anything else the user typed is an error (exit 2, one line
saying what to write instead), checked before rclpy sees the arguments -- rcl would
only warn (``-p k:=v`` outside ``--ros-args`` is its deprecated remap syntax) and go on.
"""
from __future__ import annotations

import difflib
import textwrap
from collections.abc import Iterable, Sequence
from pathlib import Path

from hopper_sim.ros.declare import Spec, node_specs
from hopper_sim.ros.node_params import NODE_READ_ONLY

HELP_FLAGS = ("-h", "--help")
_TYPE = {float: "double", int: "integer", bool: "bool", str: "string", list: "string[]"}


def prog_name(argv0: str) -> str:
    """``hopper sim`` for the ``hopper`` subcommand (argv[0] ``hopper-sim``), else argv[0]."""
    name = Path(argv0).name
    return name.replace("-", " ", 1) if name.startswith("hopper-") else name


def user_args(argv: Sequence[str]) -> list[str]:
    """The arguments outside ``--ros-args ... [--]`` sections (argv[0] excluded)."""
    out, in_ros = [], False
    for a in argv[1:]:
        if a == "--ros-args":
            in_ros = True
        elif a == "--" and in_ros:
            in_ros = False
        elif not in_ros:
            out.append(a)
    return out


def usage_line(prog: str) -> str:
    return (f"usage: {prog} [-h] [--ros-args [-p NAME:=VALUE]... [--params-file FILE] "
            "[-r FROM:=TO]...]")


def _default(spec: Spec) -> str:
    if spec.kind is str:
        return repr(spec.default)
    if spec.kind is list:
        return "[" + ", ".join(repr(x) for x in spec.default if x) + "]"
    if spec.kind is bool:
        return "true" if spec.default else "false"
    return f"{spec.default:g}" if spec.kind is float else str(spec.default)


def parameter_table(specs: dict[str, Spec], read_only: Iterable[str]) -> list[str]:
    """Two lines per parameter: name, type, default, unit, bounds; then what it does."""
    ro = set(read_only)
    width = max(len(n) for n in specs)
    lines = []
    for name, spec in specs.items():
        unit = "" if spec.unit == "-" else f" {spec.unit}"
        bounds = spec.constraints()
        head = f"  {name:<{width}}  {_TYPE[spec.kind]:<8} default {_default(spec)}{unit}"
        if bounds:
            head += f"  ({bounds})"
        if name in ro:
            head += "  [read-only: at start only]"
        lines.append(head)
        lines += textwrap.wrap(spec.doc, 88, initial_indent=" " * 6, subsequent_indent=" " * 6)
    return lines


def help_text(prog: str, doc: str, node: str) -> str:
    """``--help``: the usage line, how to set parameters, the node's doc, its parameters."""
    specs = node_specs(node)
    example = next(iter(specs))
    lines = [usage_line(prog), "", (doc or "").strip(), "",
             "Parameters (set at start with --ros-args -p NAME:=VALUE, e.g. "
             f"{prog} --ros-args -p {example}:=VALUE,",
             "or --ros-args --params-file config/hopper.yaml; while running with "
             f"ros2 param set /{node} NAME VALUE):",
             *parameter_table(specs, NODE_READ_ONLY[node])]
    return "\n".join(lines) + "\n"


def argument_error(prog: str, args: Sequence[str], node: str) -> str | None:
    """One line naming the first argument the node cannot take and what to write, or None."""
    if not args or args[0] in HELP_FLAGS:
        return None
    specs = node_specs(node)
    a = args[0]
    if a in ("-p", "--param", "--params-file", "-r", "--remap") or ":=" in a:
        rest = " ".join(args[:2] if a.startswith("-") else args[:1])
        return (f"{prog}: '{rest}' is a ROS argument outside --ros-args, not applied "
                f"(write: {prog} --ros-args {rest})")
    name = a.lstrip("-").split("=", 1)[0].replace("-", "_")
    if name in specs:
        value = a.split("=", 1)[1] if "=" in a else (args[1] if len(args) > 1 else "VALUE")
        return (f"{prog}: unknown argument '{a}' (parameters are set with "
                f"{prog} --ros-args -p {name}:={value})")
    by_last = {n.rsplit(".", 1)[-1].lower(): n for n in specs}   # --k1: control.K1
    close = [by_last[name.lower()]] if name.lower() in by_last else \
        difflib.get_close_matches(name, list(specs), n=1)
    hint = f"did you mean --ros-args -p {close[0]}:=...? " if close else ""
    return f"{prog}: unknown argument '{a}' ({hint}see {prog} --help)"


def unknown_overrides(node: str, undeclared: Iterable[str], declared: Iterable[str],
                      known: Iterable[str]) -> str | None:
    """One line for overrides (-p, params file) the node did not declare and no hopper
    node declares, or None.  Names another node declares (a shared file's ``/**``
    section) are not mistakes."""
    bad = sorted(set(undeclared) - set(known))
    if not bad:
        return None
    close = [difflib.get_close_matches(b, list(declared), n=1) for b in bad]
    hints = [f"{b} (did you mean {c[0]}?)" if c else b for b, c in zip(bad, close)]
    return f"unknown parameter(s) {', '.join(hints)}: not parameters of /{node} " \
           f"(see hopper {node} --help)"
