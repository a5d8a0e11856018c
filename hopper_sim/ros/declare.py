"""Declaring the nodes' parameters and answering ``ros2 param set``."""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Any, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from hopper_sim.model.params import ParameterError, ParamGroup, bounds_text

G = TypeVar("G", bound=ParamGroup)

_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
          bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING,
          list: ParameterType.PARAMETER_STRING_ARRAY}
_TYPE_NAMES = {ParameterType.PARAMETER_DOUBLE: "double", ParameterType.PARAMETER_INTEGER:
               "integer", ParameterType.PARAMETER_BOOL: "bool",
               ParameterType.PARAMETER_STRING: "string",
               ParameterType.PARAMETER_STRING_ARRAY: "string array"}
#: an integer given for a double (``-p duration:=5``, ``ros2 param set ... K1 1``) is taken
#: as that number; a double for an integer only when it is one, exactly (|x| < 2^53)
_EXACT_INT = 2.0 ** 53


@dataclass(frozen=True)
class Spec:
    """One parameter as declared: its default, type, bounds, unit and meaning."""

    default: Any
    doc: str
    unit: str = "-"
    kind: type = float
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple[str, ...] | None = None
    group: type[ParamGroup] | None = None   #: whose checks the value must pass
    field: str = ""

    @property
    def type(self) -> int:
        return _TYPES[self.kind]

    def constraints(self) -> str:
        """The bounds in words (ParameterDescriptor.additional_constraints, ``--help``)."""
        return bounds_text(self.lo, self.hi, self.lo_open, self.unit, self.choices)

    def descriptor(self, read_only: bool) -> ParameterDescriptor:
        unit = "" if self.unit == "-" else f" [{self.unit}]"
        d = ParameterDescriptor(description=f"{self.doc}{unit}", type=self.type,
                                additional_constraints=self.constraints(), read_only=read_only)
        if self.kind is float and self.lo is not None and self.hi is not None:
            d.floating_point_range = [FloatingPointRange(from_value=float(self.lo),
                                                         to_value=float(self.hi), step=0.0)]
        elif self.kind is int and self.lo is not None and self.hi is not None:
            d.integer_range = [IntegerRange(from_value=int(self.lo), to_value=int(self.hi),
                                            step=1)]
        return d


def group_specs(*groups: ParamGroup | type[ParamGroup]) -> dict[str, Spec]:
    """Each field of the groups by dotted name; the defaults are an instance's values, or
    a class's field defaults."""
    out = {}
    for g in groups:
        cls = g if isinstance(g, type) else type(g)
        for f in fields(cls):
            m = f.metadata
            default = f.default if g is cls else getattr(g, f.name)
            out[cls.dotted(f.name)] = Spec(default, m["doc"], m["unit"], m.get("kind", float),
                                           m.get("lo"), m.get("hi"), bool(m.get("lo_open")),
                                           m.get("choices"), cls, f.name)
    return out


def coerce(spec_type: int, p: Parameter) -> Parameter:
    """``p`` as the declared type where the number is the same (module note), else as is."""
    v = p.value
    if spec_type == ParameterType.PARAMETER_DOUBLE and p.type_ == Parameter.Type.INTEGER:
        return Parameter(p.name, Parameter.Type.DOUBLE, float(v))
    if spec_type == ParameterType.PARAMETER_INTEGER and p.type_ == Parameter.Type.DOUBLE and \
            abs(v) < _EXACT_INT and float(v).is_integer():
        return Parameter(p.name, Parameter.Type.INTEGER, int(v))
    return p


def _check_override(node: Node, name: str, spec: Spec) -> None:
    """An override (``-p``, params file) of the wrong type or out of bounds: our message.

    rclpy would raise its own exception out of declare_parameter; the node's main turns
    a ParameterError into one line and exit code 2.  The override is coerced in place
    (an integer for a double): rclpy keeps them in ``Node._parameter_overrides``.
    """
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict) or name not in overrides:
        return
    p = overrides[name] = coerce(spec.type, overrides[name])
    if p.type_.value != spec.type:
        unit = "" if spec.unit == "-" else f" [{spec.unit}]"
        raise ParameterError(f"{name}: expected a {_TYPE_NAMES[spec.type]}{unit}, got "
                             f"{p.value!r} ({_TYPE_NAMES.get(p.type_.value, p.type_.name)})")
    if spec.group is not None:
        spec.group.checked_field(spec.field, p.value)   # raises naming the bound


def declare(node: Node, specs: Mapping[str, Spec], read_only: Iterable[str] = ()
            ) -> dict[str, Any]:
    """Declare typed parameters (type, range, unit, description, read-only); their values."""
    ro = set(read_only)
    out = {}
    for name, spec in specs.items():
        _check_override(node, name, spec)
        default = spec.kind(spec.default) if spec.kind in (float, int) else spec.default
        out[name] = node.declare_parameter(name, default,
                                           spec.descriptor(name in ro)).value
    return out


def coerce_sets(node: Node):
    """A pre-set callback: numbers given as the other numeric type, as declared."""
    def pre_set(params: list[Parameter]) -> list[Parameter]:
        out = []
        for p in params:
            if node.has_parameter(p.name):
                p = coerce(node.describe_parameter(p.name).type, p)
            out.append(p)
        return out
    return pre_set


def result(ok: bool = True, reason: str = "") -> SetParametersResult:
    return SetParametersResult(successful=ok, reason=reason)


def group_defaults(*instances: ParamGroup) -> dict[str, Any]:
    return {g.dotted(k): v for g in instances for k, v in g.as_dict().items()}


def declare_group(node: Node, cls: type[G], read_only: Iterable[str] = ()) -> G:
    """Declare a node's own parameter group and validate what the node was given.

    Raises ParameterError naming the parameter (the node then exits 2 with it).
    """
    values = declare(node, group_specs(cls), read_only)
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
    from hopper_sim.model import yamlio
    from hopper_sim.run.scenario import load, resolve
    load(name_or_path)  # validate: errors name the file and line
    path = resolve(name_or_path)
    doc = yamlio.load(path.read_text(), str(path)) or {}   # the numbers load() read
    sc = doc.get("scenario") if isinstance(doc, dict) else None
    return dict((sc or {}).get("set") or {})


#: parameters outside the ParamGroups, by node
EXTRA: dict[str, dict[str, Spec]] = {
    "record": {"topics": Spec([""], "topics to record (default: all of conventions.TOPIC_TYPES)",
                              kind=list)}}


def node_specs(node: str) -> dict[str, Spec]:
    """Every parameter the node declares (its own group, the shared ones, EXTRA), by name."""
    from hopper_sim.ros.node_params import NODE_GROUPS, NODE_SHARED_GROUPS
    return {**group_specs(NODE_GROUPS[node], *NODE_SHARED_GROUPS[node]),
            **EXTRA.get(node, {})}


def known_names() -> set[str]:
    """Every parameter name some hopper node declares (a shared params file's ``/**``
    section holds the sim's and the controller's groups: not a mistake in the others)."""
    from hopper_sim.ros.node_params import NODE_GROUPS
    return {name for node in NODE_GROUPS for name in node_specs(node)} | {"use_sim_time"}
