"""Scenarios as data: parameters, initial state and a time schedule of setpoints.

A scenario file (``config/scenarios/*.yaml``)::

    scenario:
      description: Fig. 10 -- running at 0.75 m/s with leg sweeping (Method 2)
      duration: 20.0            # s
      params: hopper.yaml       # ROS 2 params file, relative to this file's config dir
      set:                      # dotted overrides of any sim or controller parameter
        control.method: 2
      initial:                  # State fields (hopper_sim.model.state.State), plus
        drop: 0.0               #   'drop': foot height above ground, leg at rest [m]
                                #   'rest: 1': standing in static equilibrium
      schedule:                 # applied when sim time reaches t
        - {t: 1.0, speed: 0.75}
        - {t: 9.0, hip_height: 1.7}
        - {t: 30.0, set: {control.descent: passive}}

Schedule keys: ``speed`` [m/s], ``height`` (foot, eq. 14) [m], ``hip_height``
(hip elevation at TOP, the "H" of Fig. 5: height + k0 + chi_min) [m],
``position`` [m], ``method`` (1-3), ``set`` (dotted parameters; ``model.g`` too,
for the gravity switch-on of Fig. 6).  A bad file raises :class:`ScenarioError`
naming the file, line and field.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from hopper_control.params import ControllerParams
from hopper_sim.model import yamlio
from hopper_sim.model.params import (
    ParameterError,
    SimParams,
    closest,
    default_config_dir,
    load_params_file,
    nest_dotted,
    unknown_name,
)
from hopper_sim.model.state import State

#: the params file of a scenario that names none
DEFAULT_PARAMS = "hopper.yaml"
SCHEDULE_KEYS = ("t", "speed", "height", "hip_height", "position", "method", "set")
INITIAL_EXTRA = ("drop", "rest")
#: the longest run a scenario (or ``--duration``) may ask for [s]: 27.8 h of sim time,
#: ~100 CPU-hours at the runner's ~300x real time
MAX_DURATION = 1.0e5


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names file, line and field."""


class OverrideError(ScenarioError):
    """An override given with the scenario (``--set KEY=VALUE``) that cannot be applied:
    the command line's mistake, not the file's."""

    def __init__(self, key: str | None, reason: str) -> None:
        self.key, self.reason = key, reason
        super().__init__(reason)


@dataclass
class ScheduleEntry:
    t: float
    changes: dict[str, Any]   # dotted parameter -> value ("control.speed", "model.g", ...)
    line: int = 0


@dataclass
class Scenario:
    name: str
    description: str
    duration: float
    sim: SimParams
    control: ControllerParams
    initial: dict[str, float]
    schedule: list[ScheduleEntry] = field(default_factory=list)
    source: str = ""


def _lines(node: yaml.Node, path: tuple = (), out: dict | None = None) -> dict:
    """Map each key path of a composed YAML tree to its 1-based line."""
    out = {} if out is None else out
    out[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            key = k.value
            out[path + (key,)] = k.start_mark.line + 1
            _lines(v, path + (key,), out)
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            _lines(v, path + (i,), out)
    return out


def resolve(name_or_path: str | Path) -> Path:
    """A path, or a bare name like ``fig10`` looked up in config/scenarios/."""
    p = Path(name_or_path)
    if p.exists():
        return p
    for cand in (default_config_dir() / "scenarios" / f"{name_or_path}.yaml",
                 default_config_dir() / f"{name_or_path}.yaml"):
        if cand.exists():
            return cand
    names = scenario_names()
    near = closest(str(name_or_path), names) or names
    raise ScenarioError(f"{name_or_path}: no such file, and no scenario of that name "
                        f"(scenarios: {', '.join(near)}{'' if near is names else ', ...'})")


def scenario_names() -> list[str]:
    """The shipped scenarios (config/scenarios/*.yaml), by name."""
    return sorted(p.stem for p in (default_config_dir() / "scenarios").glob("*.yaml"))


def params_beside(scenario_file: Path, params: str) -> Path:
    """The file a scenario's ``params:`` names: beside the scenario file, else in config/."""
    beside = scenario_file.parent / params
    return beside if beside.exists() else default_config_dir() / params


def params_path(name_or_path: str | Path) -> Path:
    """The ROS 2 params file a scenario runs with (a bare params file: itself), absolute."""
    load(name_or_path)  # a bad file: the error names its line
    path = resolve(name_or_path)
    sc = (yamlio.load(path.read_text(), str(path)) or {}).get("scenario")
    if sc is None:
        return path.resolve()
    return params_beside(path, sc.get("params", DEFAULT_PARAMS)).resolve()


def split_overrides(overrides: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Dotted overrides -> (sim overrides, controller overrides without 'control.')."""
    sim, ctl = {}, {}
    for k, v in overrides.items():
        group, _, name = str(k).partition(".")
        if k not in parameter_names():
            raise ParameterError(unknown_name("parameter", k, parameter_names()))
        if group == "control":
            ctl[name] = v
        else:
            sim[k] = v
    return sim, ctl


def parameter_names() -> list[str]:
    """Every dotted parameter an override may name (``control.K1``, ``model.g``, ...)."""
    groups = [ControllerParams, *SimParams.GROUPS.values()]
    return [name for g in groups for name, *_ in g.describe()]


def _blamed(changes: dict[str, Any], exc: Exception) -> str | None:
    """The key of ``changes`` an error names (its message quotes the dotted name)."""
    return next((k for k in changes if str(k) in str(exc)), None) or next(
        (k for k in changes if str(k).split(".")[-1] in str(exc)), None)


def _overridden(sim: SimParams, ctl: ControllerParams, overrides: dict[str, Any]
                ) -> tuple[SimParams, ControllerParams]:
    """``overrides`` applied; :class:`OverrideError` naming the bad one."""
    try:
        sim_o, ctl_o = split_overrides(overrides)
        return sim.with_overrides(sim_o), ctl.replace(**ctl_o)
    except (ParameterError, TypeError) as exc:
        raise OverrideError(_blamed(overrides, exc), str(exc)) from exc


def load_params(params_file: Path) -> tuple[SimParams, ControllerParams]:
    """Sim and controller parameters from one ROS 2 params file."""
    sim = SimParams.from_ros_params(load_params_file(params_file, "sim"))
    ctl_ros = nest_dotted(load_params_file(params_file, "controller"))
    ctl = ControllerParams.from_mapping(ctl_ros.get("control"))
    return sim, ctl


def load(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Load a scenario file, or a bare params file (no schedule, 10 s)."""
    path = resolve(name_or_path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not a text file ({exc.reason})") from exc
    try:
        node = yamlio.compose(text, str(path))
        doc = yamlio.load(text, str(path)) or {}
    except yamlio.YAMLSyntaxError as exc:
        raise ScenarioError(str(exc)) from exc
    lines = _lines(node) if node is not None else {}

    def err(where: tuple, msg: str) -> ScenarioError:
        line = lines.get(where) or lines.get(where[:-1], 0)
        return ScenarioError(f"{path}:{line}: {'.'.join(map(str, where))}: {msg}")

    if not isinstance(doc, dict):
        raise ScenarioError(f"{path}:1: expected a mapping")
    if "scenario" not in doc:
        # a plain ROS params file: run it with the placeholder schedule
        try:
            sim, ctl = load_params(path)
        except (ParameterError, TypeError) as exc:
            raise ScenarioError(f"{path}: {exc}") from exc
        sim, ctl = _overridden(sim, ctl, overrides or {})
        return Scenario(path.stem, "parameters file", 10.0, sim, ctl, {}, [], str(path))

    sc = doc["scenario"]
    root = ("scenario",)
    if not isinstance(sc, dict):
        raise err(root, "expected a mapping")
    known = {"description", "duration", "params", "set", "initial", "schedule"}
    for k in sc:
        if k not in known:
            raise err(root + (k,), f"unknown field; known: {sorted(known)}")
    duration = sc.get("duration", 10.0)
    if not isinstance(duration, (int, float)) or isinstance(duration, bool) or not (
            0.0 < duration <= MAX_DURATION):
        raise err(root + ("duration",), f"must be a number of seconds in (0, "
                                        f"{MAX_DURATION:g}], got {duration!r}")
    params_file = sc.get("params", DEFAULT_PARAMS)
    pf = params_beside(path, params_file)
    if not pf.exists():
        raise err(root + ("params",), f"params file {params_file!r} not found")
    try:
        sim, ctl = load_params(pf)
    except ParameterError as exc:
        raise err(root + ("params",), str(exc)) from exc
    set_ = sc.get("set") or {}
    if not isinstance(set_, dict):
        raise err(root + ("set",), "expected a mapping of dotted parameters")
    try:
        sim_o, ctl_o = split_overrides(set_)
        sim = sim.with_overrides(sim_o)
        ctl = ctl.replace(**ctl_o)
    except (ParameterError, TypeError) as exc:
        key = _blamed(set_, exc)
        raise err(root + ("set", key) if key else root + ("set",), str(exc)) from exc
    # the overrides apply on top of the file's set: a bad one is the caller's mistake
    sim, ctl = _overridden(sim, ctl, overrides or {})
    initial = dict(sc.get("initial") or {})
    state_fields = set(State.__dataclass_fields__) | set(INITIAL_EXTRA)
    for k, v in initial.items():
        if k not in state_fields:
            raise err(root + ("initial", k), f"unknown state field; known: "
                                             f"{sorted(state_fields)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or abs(v) > 1e6:
            raise err(root + ("initial", k), f"must be a finite number, got {v!r}")
    schedule = []
    last_t = -1.0
    for i, entry in enumerate(sc.get("schedule") or []):
        where = root + ("schedule", i)
        if not isinstance(entry, dict) or "t" not in entry:
            raise err(where, "each entry needs a time 't' and setpoints")
        changes: dict[str, Any] = {}
        for k, v in entry.items():
            if k not in SCHEDULE_KEYS:
                raise err(where + (k,), f"unknown key; known: {list(SCHEDULE_KEYS)}")
            if k == "t":
                continue
            if k == "set":
                if not isinstance(v, dict):
                    raise err(where + (k,), "expected a mapping of dotted parameters")
                changes.update(v)
            elif k == "hip_height":
                changes["control.height"] = v - sim.model.k0 - sim.actuator.chi_min
            else:
                changes[f"control.{k}"] = v
        t = entry["t"]
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0.0 <= t <= duration:
            raise err(where + ("t",), f"must be a time in [0, duration={duration}], got {t!r}")
        if t < last_t:
            raise err(where + ("t",), f"schedule times must not decrease ({t} < {last_t})")
        last_t = t
        # validate now, so a bad value is reported with its line, not mid-run
        try:
            sim_o, ctl_o = split_overrides(changes)
            sim.with_overrides(sim_o)
            ctl.replace(**ctl_o)
        except (ParameterError, TypeError) as exc:
            raise err(where, str(exc)) from exc
        schedule.append(ScheduleEntry(float(t), changes, lines.get(where, 0)))
    return Scenario(path.stem, str(sc.get("description", "")), float(duration), sim, ctl,
                    initial, schedule, str(path))
