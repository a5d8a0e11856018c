"""Declaring the nodes' parameters and answering ``ros2 param set``."""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import fields
from typing import Any, TypeVar

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node

from hopper_sim.model.params import ParamGroup

G = TypeVar("G", bound=ParamGroup)


def group_docs(*groups: type[ParamGroup]) -> dict[str, str]:
    return {name: f"{doc} [{unit}]" for g in groups for name, _, unit, doc in g.describe()}


def declare(node: Node, defaults: Mapping[str, Any], docs: Mapping[str, str] | None = None,
            read_only: Iterable[str] = ()) -> dict[str, Any]:
    """Declare parameters (dynamically typed: ``K1: 1`` is fine for a float); their values."""
    docs = docs or {}
    ro = set(read_only)
    out = {}
    for name, default in defaults.items():
        desc = ParameterDescriptor(description=docs.get(name, ""), dynamic_typing=True,
                                   read_only=name in ro)
        out[name] = node.declare_parameter(name, default, desc).value
    return out


def result(ok: bool = True, reason: str = "") -> SetParametersResult:
    return SetParametersResult(successful=ok, reason=reason)


def group_defaults(*instances: ParamGroup) -> dict[str, Any]:
    return {g.dotted(k): v for g in instances for k, v in g.as_dict().items()}


def declare_group(node: Node, cls: type[G], read_only: Iterable[str] = ()) -> G:
    """Declare a node's own parameter group and validate what the node was given.

    Raises ParameterError naming the parameter (the node then exits 2 with it).
    """
    defaults = {cls.dotted(f.name): f.default for f in fields(cls)}
    values = declare(node, defaults, group_docs(cls), read_only)
    return cls.from_mapping({f.name: values[cls.dotted(f.name)] for f in fields(cls)})


def changes(cls: type[ParamGroup], params: Iterable[Any]) -> dict[str, Any]:
    """The values ``params`` (rclpy Parameters) set in ``cls``'s group, by field name."""
    names = {cls.dotted(f.name): f.name for f in fields(cls)}
    return {names[p.name]: p.value for p in params if p.name in names}


def scenario_overrides(name_or_path: str) -> dict[str, Any]:
    """The raw ``set:`` overrides of a scenario file ({} for a plain params file).

    Nodes given ``scenario`` apply these on top of their ROS parameters, so a
    node started with ``--params-file P -p scenario:=S`` has the parameters
    ``hopper run S`` uses when S names P as its ``params``.
    """
    import yaml

    from hopper_sim.run.scenario import load, resolve
    load(name_or_path)  # validate: errors name the file and line
    doc = yaml.safe_load(resolve(name_or_path).read_text()) or {}
    sc = doc.get("scenario") if isinstance(doc, dict) else None
    return dict((sc or {}).get("set") or {})
