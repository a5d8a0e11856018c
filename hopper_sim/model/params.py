"""Typed, validated parameters with units, loaded from ROS 2 params files.

Every parameter group is a frozen dataclass whose fields carry their unit, bounds
and meaning in ``metadata``.  One YAML file written as a ROS 2 params file::

    sim:
      ros__parameters:
        model: {M1: 1.0, ...}
        actuator: {chi_min: 0.02, ...}

serves both ``ros2 run hopper_sim sim --ros-args --params-file config/hopper.yaml``
(nested keys become the dotted ROS parameter names ``model.M1``) and the headless
runner (:func:`load_params_file`).  Defaults are the paper's Appendix II.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

#: below this magnitude a nonzero value is refused (smaller than any quantity of the model,
#: and far above the subnormal floats)
_SMALLEST_PHYSICAL = 1e-30


class ParameterError(ValueError):
    """A parameter is missing, unknown, of the wrong type or out of its bounds."""


def closest(name: str, known: Iterable[str], n: int = 3) -> list[str]:
    """The ``n`` known names most like ``name``, closest first (difflib's ratio)."""
    return difflib.get_close_matches(str(name), list(known), n=n, cutoff=0.5)


def unknown_name(what: str, name: str, known: Iterable[str]) -> str:
    """``unknown parameter control.K (did you mean control.K1, control.K2?)``, or the
    known names when none is close."""
    known = sorted(known)
    near = closest(name, known)
    hint = (f"did you mean {', '.join(near)}?" if near
            else f"known: {', '.join(known[:12])}{', ...' if len(known) > 12 else ''}")
    return f"unknown {what} {name} ({hint})"


def param(default: Any, unit: str, doc: str, lo: float | None = None,
          hi: float | None = None, lo_open: bool = False, kind: type = float,
          choices: tuple[str, ...] | None = None) -> Any:
    """A dataclass field with unit, bounds (``lo`` < or <= value <= ``hi``) and a doc.

    ``kind`` is float, int, bool or str (``choices`` then lists the legal values).
    """
    return field(default=default, metadata=dict(unit=unit, doc=doc, lo=lo, hi=hi,
                                                lo_open=lo_open, kind=kind, choices=choices))


G = TypeVar("G", bound="ParamGroup")


def bounds_text(lo: float | None, hi: float | None, lo_open: bool = False, unit: str = "-",
                choices: tuple[str, ...] | None = None) -> str:
    """A parameter's bounds in words: ``0 < value <= 3.2 rad``, ``one of: a, b`` or ""."""
    if choices:
        return "one of: " + ", ".join(choices)
    if lo is None and hi is None:
        return ""
    low = "" if lo is None else f"{lo:g} {'<' if lo_open else '<='} "
    high = "" if hi is None else f" <= {hi:g}"
    return f"{low}value{high}" + ("" if unit == "-" else f" {unit}")


@dataclass(frozen=True)
class ParamGroup:
    """Base: validation on construction, construction from (nested) mappings."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = self.checked_field(f.name, getattr(self, f.name))
            object.__setattr__(self, f.name, value)
        self.check()

    @classmethod
    def checked_field(cls, field_name: str, value: Any) -> Any:
        """One field's value after its own checks (type, finite, bounds), cross-field
        checks (:meth:`check`) aside; raises ParameterError naming the parameter."""
        meta = next(f for f in fields(cls) if f.name == field_name).metadata
        kind = meta.get("kind", float)
        name = cls.dotted(field_name)
        if kind is bool:
            if not isinstance(value, bool):
                raise ParameterError(f"{name}: expected true/false, got {value!r}")
            return value
        if kind is str:
            choices = meta.get("choices")
            if not isinstance(value, str) or (choices and value not in choices):
                raise ParameterError(f"{name}: expected one of {choices}, got {value!r}")
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{name}: expected a number [{meta['unit']}], got {value!r}")
        if not math.isfinite(value):       # before int(): int(inf) raises
            raise ParameterError(f"{name}: must be finite, got {value!r}")
        if kind is int and int(value) != value:
            raise ParameterError(f"{name}: expected an integer, got {value!r}")
        if value != 0 and abs(value) < _SMALLEST_PHYSICAL:
            # a subnormal float is a slip or an attack, never a quantity: a period of
            # 5e-324 s passes "> 0" and then floods or divides by zero
            raise ParameterError(f"{name} = {value!r}: not a physical value "
                                 f"(|value| < {_SMALLEST_PHYSICAL:g})")
        lo, hi = meta.get("lo"), meta.get("hi")
        if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
            op = ">" if meta.get("lo_open") else ">="
            raise ParameterError(f"{name} = {value} {meta['unit']}: must be {op} {lo}")
        if hi is not None and value > hi:
            raise ParameterError(f"{name} = {value} {meta['unit']}: must be <= {hi}")
        return kind(value)

    def check(self) -> None:
        """Cross-field checks; override."""

    @classmethod
    def prefix(cls) -> str:
        return cls.PREFIX  # type: ignore[attr-defined]

    @classmethod
    def dotted(cls, name: str) -> str:
        """The parameter's full name: ``group.name``, or ``name`` for a group without prefix."""
        return f"{cls.prefix()}.{name}" if cls.prefix() else name

    @classmethod
    def from_mapping(cls: type[G], mapping: Mapping[str, Any] | None) -> G:
        """Build from ``{name: value}``; unknown names are an error naming them."""
        mapping = dict(mapping or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(mapping) - known)
        if unknown:
            raise ParameterError(unknown_name("parameter", cls.dotted(unknown[0]),
                                              [cls.dotted(k) for k in known]))
        return cls(**mapping)

    def replace(self: G, **changes: Any) -> G:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def describe(cls) -> list[tuple[str, Any, str, str]]:
        """(dotted name, default, unit, doc) for the README and ``--help``."""
        return [(cls.dotted(f.name), f.default, f.metadata["unit"], f.metadata["doc"])
                for f in fields(cls)]


@dataclass(frozen=True)
class ModelParams(ParamGroup):
    """Mechanical model of Fig. 1; defaults from Appendix II."""

    PREFIX = "model"
    # upper bounds: far beyond a legged robot, and finite products in the dynamics
    M1: float = param(1.0, "kg", "leg mass (below the spring)", lo=0.0, lo_open=True, hi=1e4)
    M2: float = param(10.0, "kg", "body mass", lo=0.0, lo_open=True, hi=1e4)
    I1: float = param(1.0, "kg m^2", "leg moment of inertia about its CG", lo=0.0, lo_open=True,
                      hi=1e4)
    I2: float = param(10.0, "kg m^2", "body moment of inertia about its CG", lo=0.0,
                      lo_open=True, hi=1e4)
    r1: float = param(0.5, "m", "foot to leg CG", lo=0.0, hi=10.0)
    r2: float = param(0.4, "m", "hip to body CG", lo=0.0, hi=10.0)
    k0: float = param(1.0, "m", "rest length of the leg spring", lo=0.0, lo_open=True, hi=10.0)
    K_L: float = param(1.0e3, "N/m", "leg spring stiffness", lo=0.0, lo_open=True, hi=1e8)
    K_L2: float = param(1.0e5, "N/m", "mechanical stop stiffness", lo=0.0, lo_open=True,
                        hi=1e9)
    B_L2: float = param(125.0, "N s/m", "mechanical stop damping", lo=0.0, hi=1e6)
    K_G: float = param(1.0e4, "N/m", "ground stiffness (x and y)", lo=0.0, lo_open=True, hi=1e9)
    B_G: float = param(75.0, "N s/m", "ground damping (x and y)", lo=0.0, hi=1e6)
    g: float = param(9.81, "m/s^2", "gravity (0 before the switch-on of Fig. 6)", lo=0.0, hi=100.0)

    def check(self) -> None:
        if self.r1 > self.k0:
            raise ParameterError(f"model.r1 = {self.r1} m: the leg CG must lie on the leg "
                                 f"(r1 <= k0 = {self.k0} m)")


@dataclass(frozen=True)
class ActuatorParams(ParamGroup):
    """Leg position actuator in series with the spring (Sec. II, eq. 2).

    The paper fixes neither the stroke nor k of eq. (2).  We choose a 0.18 m stroke
    starting 0.02 m above zero (chi_min > 0 as the paper requires): enough to pump
    from rest to H = 0.4 m in a few hops (Fig. 2) and to shorten the leg by 0.18 m
    for ground clearance in flight.  Eq. (2), chi = chi_0 + k t^2, is realised as a
    time-optimal move of bounded acceleration: accelerate at 2k towards the target,
    then decelerate at 2k to stop on it -- two quadratic arcs.  With 2k = 200 m/s^2
    a full stroke takes 60 ms, a fifth of a stance.
    """

    PREFIX = "actuator"
    chi_min: float = param(0.02, "m", "shortest actuator length", lo=0.0, lo_open=True, hi=2.0)
    chi_max: float = param(0.20, "m", "longest actuator length", lo=0.0, lo_open=True, hi=2.0)
    accel: float = param(200.0, "m/s^2", "|chi''| = 2k of eq. (2)", lo=0.0, lo_open=True,
                         hi=1e5)
    tau_max: float = param(2000.0, "N m", "hip motor torque limit: the sim saturates every "
                           "torque here, the controller and the safe outputs clamp to it",
                           lo=1.0, hi=1.0e5)

    def check(self) -> None:
        if not self.chi_min < self.chi_max:
            raise ParameterError(f"actuator.chi_min = {self.chi_min} m must be < "
                                 f"actuator.chi_max = {self.chi_max} m")


@dataclass(frozen=True)
class IntegratorParams(ParamGroup):
    """Hybrid Runge-Kutta with located events; one output sample per control tick."""

    PREFIX = "integrator"
    rate_hz: float = param(1000.0, "Hz", "output / control rate", lo=1.0, hi=1.0e5)
    method: str = param("rk6", "-", "Runge-Kutta method: rk6 (Butcher's 7 stages, order 6) "
                        "or rk4 (classical, 4 stages)", kind=str, choices=("rk6", "rk4"))
    substeps: int = param(1, "-", "Runge-Kutta steps per tick", lo=1, hi=10000, kind=int)
    stop_refine: int = param(2, "-", "on the mechanical stop, steps this many times shorter "
                             "(its K_L2 is the model's fastest mode)", lo=1, hi=64, kind=int)
    event_tol: float = param(1.0e-12, "s", "event time tolerance", lo=0.0, lo_open=True,
                             hi=1.0e-4)
    max_energy: float = param(1.0e5, "J", "|energy| above this is reported as a blow-up",
                              lo=0.0, lo_open=True, hi=1e9)

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class SimParams:
    """All parameters of the ``sim`` node."""

    model: ModelParams = field(default_factory=ModelParams)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    integrator: IntegratorParams = field(default_factory=IntegratorParams)

    GROUPS = {"model": ModelParams, "actuator": ActuatorParams, "integrator": IntegratorParams}

    #: the largest (omega h, B/m h) each method steps, with a margin: RK4 is stable to
    #: ~2.8 on both axes; rk6 to 2.85 on the real axis, but an undamped mode grows by
    #: ~(omega h)^8 / 1512 a step (7e-4 at 1), so its oscillators get the smaller bound
    STEP_LIMITS = {"rk4": (2.0, 2.0), "rk6": (1.0, 2.0)}

    def __post_init__(self) -> None:
        """Refuse a model the integrator cannot step: a spring too stiff or a damper too
        strong for the step would blow up on the first contact, not err.

        The stiffest spring (ground, stop, leg) acts on the lightest effective mass:
        the stop between leg and body on their reduced mass, the ground on the foot,
        where the leg's mass and inertia meet (1 / (1/M1 + r1^2/I1)).  Each phase of
        the leg is checked at its own step: the spring's (ground and leg spring) and
        the stop's (ground and stop), stop_refine times shorter.
        """
        m, ip = self.model, self.integrator
        h = ip.dt / ip.substeps
        foot = 1.0 / (1.0 / m.M1 + m.r1 * m.r1 / m.I1)
        legs = m.M1 * m.M2 / (m.M1 + m.M2)
        lim_omega, lim_rate = self.STEP_LIMITS[ip.method]
        for phase, step, springs, dampers in (
                ("on the spring", h, ((m.K_G, foot), (m.K_L, legs)), ((m.B_G, foot),)),
                ("on the stop", h / ip.stop_refine, ((m.K_G, foot), (m.K_L2, legs)),
                 ((m.B_G, foot), (m.B_L2, legs)))):
            k, mk = max(springs, key=lambda km: km[0] / km[1])
            b, mb = max(dampers, key=lambda bm: bm[0] / bm[1])
            omega, rate = math.sqrt(k / mk), b / mb
            if omega * step > lim_omega or rate * step > lim_rate:
                raise ParameterError(
                    f"model: {phase}, a spring of {k:g} N/m on {mk:.3g} kg or a damper of "
                    f"{b:g} N s/m on {mb:.3g} kg is too fast for {ip.method} steps of "
                    f"{step:.3g} s (omega h = {omega * step:.3g}, stable below {lim_omega}; "
                    f"B/m h = {rate * step:.3g}, below {lim_rate}): raise "
                    f"integrator.substeps, integrator.stop_refine or integrator.rate_hz")

    @classmethod
    def from_ros_params(cls, ros_params: Mapping[str, Any]) -> SimParams:
        nested = nest_dotted(ros_params)
        unknown = sorted(set(nested) - set(cls.GROUPS) - IGNORED_ROS_PARAMS)
        if unknown:
            raise ParameterError(f"sim: unknown parameter group(s) {unknown}; "
                                 f"known: {sorted(cls.GROUPS)}")
        return cls(**{k: g.from_mapping(nested.get(k)) for k, g in cls.GROUPS.items()})

    def with_overrides(self, overrides: Mapping[str, Any]) -> SimParams:
        """Apply ``{"model.K_L": 2000.0, ...}`` (dotted names, as ``--set`` gives them)."""
        groups = {k: getattr(self, k).as_dict() for k in self.GROUPS}
        for key, value in overrides.items():
            group, _, name = key.partition(".")
            if group not in groups or name not in groups[group]:
                raise ParameterError(unknown_name("sim parameter", key, [
                    f"{g}.{n}" for g, names in groups.items() for n in names]))
            groups[group][name] = value
        return SimParams(**{k: g.from_mapping(groups[k]) for k, g in self.GROUPS.items()})


#: ROS parameters every node has, and the nodes' own safety groups (hopper_control.safety:
#: ``safety.*`` watchdogs and safe output, ``limits.*`` setpoint limits), which the
#: simulation's groups ignore
IGNORED_ROS_PARAMS = {"use_sim_time", "qos_overrides", "safety", "limits"}


def nest_dotted(mapping: Mapping[str, Any]) -> dict[str, Any]:
    """``{"model.M1": 1}`` and ``{"model": {"M1": 1}}`` both become the nested form."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        head, _, rest = str(key).partition(".")
        if rest:
            out.setdefault(head, {})
            out[head].update(nest_dotted({rest: value}))
        elif isinstance(value, Mapping):
            out.setdefault(head, {})
            out[head].update(nest_dotted(value))
        else:
            out[head] = value
    return out


def flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Inverse of :func:`nest_dotted`: dotted names as ROS declares them."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def load_params_file(path: str | Path, node: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node`` in a ROS 2 params file (``/**`` merged first)."""
    from hopper_sim.model import yamlio
    path = Path(path)
    try:
        doc = yamlio.load(path.read_text(), str(path)) or {}
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read params file: {exc.strerror}") from exc
    except yamlio.YAMLSyntaxError as exc:
        raise ParameterError(str(exc)) from exc
    if not isinstance(doc, dict):
        raise ParameterError(f"{path}: expected '<node>: ros__parameters: ...' at top level")
    merged: dict[str, Any] = {}
    for key in ("/**", node, "/" + node):
        section = doc.get(key)
        if section is None:
            continue
        if not isinstance(section, dict) or "ros__parameters" not in section:
            raise ParameterError(f"{path}: section {key!r} needs a 'ros__parameters' mapping")
        merged.update(flatten(section["ros__parameters"] or {}))
    return merged


def default_config_dir() -> Path:
    """``config/`` of a source checkout, else the installed share directory."""
    here = Path(__file__).resolve().parents[2] / "config"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("hopper_sim")) / "config"
    except Exception:
        import sys
        return Path(sys.prefix) / "share" / "hopper_sim" / "config"
