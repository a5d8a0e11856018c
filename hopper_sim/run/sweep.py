"""Parameter sweeps: a spec, its grid of points, one table row per point, resume.

A sweep spec (YAML)::

    sweep:
      scenario: fig10                  # a scenario name, or a file (relative to the spec)
      duration: 20.0                   # optional override [s]
      grid:                            # cartesian product of dotted parameters
        control.K1: [0.1, 0.15, 0.2, 0.25, 0.3]
        control.speed: {start: 0.25, stop: 2.0, num: 8}
      metrics: [speed_error, max_abs_theta2]   # optional: the heat maps to draw
      stability: true                  # optional: the return map's spectral radius per point

A grid parameter holds for the whole run: it replaces the scenario's ``set:`` value
*and* the value of every schedule entry that sets the same parameter (their times
are kept), so ``control.speed`` on ``fig10`` is the speed it accelerates to at t = 1 s.

This module is the pure part of ``hopper sweep`` (the app layer adds the executors:
in-process, a local Dask cluster, or a scheduler address): parsing and validating
the spec, expanding the grid lazily, the point's stable id, the row of one point
(:func:`point_row`), the only place that runs simulations (:func:`evaluate_chunk`),
and the table written row by row (:class:`ResultsTable`) with its resume rule.
"""
from __future__ import annotations

import csv
import dataclasses
import difflib
import hashlib
import io
import itertools
import json
import math
import os
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hopper_control.params import ControllerParams
from hopper_sim.model.params import ParameterError, SimParams
from hopper_sim.physics.sim import SimulationDiverged
from hopper_sim.run import metrics
from hopper_sim.run.scenario import Scenario, ScenarioError, _lines, load, resolve, split_overrides

SPEC_FIELDS = ("scenario", "duration", "grid", "metrics", "stability", "description")
RANGE_FIELDS = ("start", "stop", "num")
#: a grid larger than this is refused (a typo like num: 1e9 is not a sweep)
MAX_POINTS = 10_000_000
#: hops in the second half of a setpoint plateau are its settled gait (metrics.plateaus)
SETTLE_FRACTION = 0.5

TABLE_NAME = "results.csv"
SPEC_COPY = "spec.yaml"

#: status of a point: its run finished upright, fell (the controller's fall rule,
#: metrics.find_fall), diverged (the integrator's blow-up check), or could not run
#: (a combination of grid values a parameter group refuses, or an unexpected error)
STATUSES = ("ok", "fell", "diverged", "error")

#: metric column -> meaning (README "Sweeps"); the settled gait is the hops in the
#: second half of the final setpoint plateau, before any fall
METRIC_DOCS = {
    "status": "ok, fell, diverged or error",
    "fell": "True if the run crossed the controller's fall limits",
    "t_fall": "time of the first fallen sample [s] (empty if upright)",
    "fall_cause": "theta2 (body past control.fall_theta2) or hip (below control.fall_hip)",
    "detail": "the fall, divergence or error in words",
    "hops": "complete hops before the fall (or the end)",
    "speed_setpoint": "final speed setpoint [m/s]",
    "mean_speed": "mean stride speed x2' of the settled gait [m/s]",
    "speed_error": "mean_speed - speed_setpoint [m/s]",
    "height_setpoint": "final hopping-height setpoint (foot apex, eq. 14) [m]",
    "apex_height_error": "mean foot apex of the settled gait - height_setpoint [m]",
    "max_abs_theta2": "max |theta2| over the settled gait [rad]",
    "spectral_radius": "largest |multiplier| of the TOP-to-TOP return map at the final "
                       "setpoints (run/stability.py; stability: true only)",
}
#: numeric metrics that heat maps can show (default: all that apply)
PLOTTABLE = ("speed_error", "max_abs_theta2", "apex_height_error", "mean_speed", "t_fall",
             "hops", "spectral_radius")


class SweepError(ValueError):
    """A spec, grid or output directory that cannot be used; the message names it."""


@dataclass(frozen=True)
class Axis:
    key: str                   #: dotted parameter, e.g. control.K1
    values: tuple              #: its values in grid order


@dataclass(frozen=True)
class Job:
    """What a worker needs to run any point of the sweep (small, picklable)."""
    scenario: str              #: absolute path of the scenario file
    duration: float | None     #: override [s], or None for the scenario's
    stability: bool            #: also compute the return map's spectral radius


@dataclass(frozen=True)
class Point:
    index: int                 #: position in the grid (row-major, last axis fastest)
    id: str                    #: stable id from the parameter values (point_id)
    params: tuple              #: ((key, value), ...) in axis order

    def overrides(self) -> dict[str, Any]:
        return dict(self.params)


@dataclass(frozen=True)
class Spec:
    path: str
    text: str
    job: Job
    axes: tuple[Axis, ...]
    metrics: tuple[str, ...]
    description: str = ""

    @property
    def size(self) -> int:
        return math.prod(len(a.values) for a in self.axes)

    @property
    def keys(self) -> list[str]:
        return [a.key for a in self.axes]

    def fingerprint(self) -> str:
        """What fixes the table's content: scenario, duration, stability and grid."""
        return json.dumps({"scenario": self.job.scenario, "duration": self.job.duration,
                           "stability": self.job.stability,
                           "grid": [[a.key, list(a.values)] for a in self.axes]})

    def columns(self) -> list[str]:
        return table_columns(self.keys, self.job.stability)


def known_parameters() -> list[str]:
    """Every dotted parameter a grid may name."""
    names = [ControllerParams.dotted(f.name) for f in fields(ControllerParams)]
    for group in SimParams.GROUPS.values():
        names += [group.dotted(f.name) for f in fields(group)]
    return names


def point_id(params: Iterable[tuple[str, Any]]) -> str:
    """A stable id of a point: a hash of its parameter values (JSON floats round-trip),
    the same in every run of the same spec, whatever the order of completion."""
    text = json.dumps(sorted([k, v] for k, v in params))
    return hashlib.sha1(text.encode()).hexdigest()[:16]


# -- the spec -------------------------------------------------------------------------

def load_spec(path: str | Path) -> Spec:
    """Parse and validate a spec file: structure, scenario, each axis value once.

    Raises :class:`SweepError` with ``file:line: field: what`` for the first problem.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SweepError(f"{path}: cannot read the spec: {exc.strerror}") from exc
    return parse_spec(text, path)


def parse_spec(text: str, path: str | Path = "<spec>") -> Spec:
    path = Path(path)
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SweepError(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from exc
    lines = _lines(node) if node is not None else {}

    def err(where: tuple, msg: str) -> SweepError:
        line = lines.get(where) or lines.get(where[:-1], 1)
        return SweepError(f"{path}:{line}: {'.'.join(map(str, where))}: {msg}")

    if not isinstance(doc, dict) or "sweep" not in doc:
        raise SweepError(f"{path}:1: expected a mapping with a 'sweep:' section")
    sw = doc["sweep"]
    root = ("sweep",)
    if not isinstance(sw, dict):
        raise err(root, "expected a mapping")
    for k in sw:
        if k not in SPEC_FIELDS:
            raise err(root + (k,), f"unknown field; known: {list(SPEC_FIELDS)}")
    # the scenario: a name, or a file relative to the spec (then the working directory)
    name = sw.get("scenario")
    if not isinstance(name, str) or not name:
        raise err(root + ("scenario",), "needs a scenario name (fig10) or file")
    beside = path.parent / name
    try:
        sc_path = (beside if beside.is_file() else resolve(name)).resolve()
        base = load(sc_path)
    except (ScenarioError, ParameterError) as exc:
        raise err(root + ("scenario",), str(exc)) from exc
    duration = sw.get("duration")
    if duration is not None and (isinstance(duration, bool)
                                 or not isinstance(duration, (int, float))
                                 or not 0.0 < duration <= 1.0e5):
        raise err(root + ("duration",), f"must be a number of seconds in (0, 1e5], got "
                                        f"{duration!r}")
    stab = sw.get("stability", False)
    if not isinstance(stab, bool):
        raise err(root + ("stability",), f"expected true or false, got {stab!r}")
    grid = sw.get("grid")
    if not isinstance(grid, dict) or not grid:
        raise err(root + ("grid",), "needs at least one parameter: "
                                    "{control.K1: [0.1, 0.2], ...}")
    known = known_parameters()
    axes = []
    for key, spec_values in grid.items():
        where = root + ("grid", key)
        if not isinstance(key, str) or key not in known:
            close = sorted(difflib.get_close_matches(str(key), known, n=3, cutoff=0.6),
                           key=lambda c: (-difflib.SequenceMatcher(None, str(key), c).ratio(),
                                          c))
            hint = (f"did you mean {', '.join(close)}?" if close else
                    f"expected control.* or {', '.join(g + '.*' for g in SimParams.GROUPS)}")
            raise err(where, f"unknown parameter; {hint}")
        values = _axis_values(spec_values, lambda msg, w=where: err(w, msg))
        for i, v in enumerate(values):
            try:
                check_value(base, key, v)
            except ParameterError as exc:
                raise err(where + (i,) if isinstance(spec_values, list) else where,
                          f"value {v!r} refused: {exc}{_yaml_number_hint(v)}") from exc
        axes.append(Axis(key, tuple(values)))
    size = math.prod(len(a.values) for a in axes)
    if size > MAX_POINTS:
        raise err(root + ("grid",), f"{size} points: more than {MAX_POINTS}")
    want = sw.get("metrics")
    if want is None:
        chosen = tuple(m for m in PLOTTABLE if stab or m != "spectral_radius")
    else:
        if not isinstance(want, list) or not want:
            raise err(root + ("metrics",), f"expected a list of {list(PLOTTABLE)}")
        for i, m in enumerate(want):
            if m not in PLOTTABLE:
                raise err(root + ("metrics", i), f"unknown metric {m!r}; known: "
                                                 f"{list(PLOTTABLE)}")
            if m == "spectral_radius" and not stab:
                raise err(root + ("metrics", i), "spectral_radius needs stability: true")
        chosen = tuple(want)
    job = Job(str(sc_path), None if duration is None else float(duration), stab)
    return Spec(str(path), text, job, tuple(axes), chosen, str(sw.get("description", "")))


def _axis_values(v: Any, err) -> list:
    """A list of scalars, or {start, stop, num} (num evenly spaced, both ends included)."""
    if isinstance(v, list):
        if not v:
            raise err("empty list of values")
        for x in v:
            if isinstance(x, (dict, list)) or x is None:
                raise err(f"each value must be a number, true/false or a word, got {x!r}")
            if isinstance(x, float) and not math.isfinite(x):
                raise err(f"values must be finite, got {x!r}")
        # 1 and 1.0 are the same parameter value (the group converts it): one point
        same = {float(x) if isinstance(x, (int, float)) and not isinstance(x, bool)
                else repr(x) for x in v}
        if len(same) != len(v):
            raise err("a value is listed twice (each point must be unique)")
        return list(v)
    if isinstance(v, dict):
        unknown = sorted(set(v) - set(RANGE_FIELDS))
        missing = [k for k in RANGE_FIELDS if k not in v]
        if unknown or missing:
            raise err(f"a range needs exactly {{start, stop, num}}"
                      f"{'; unknown ' + str(unknown) if unknown else ''}"
                      f"{'; missing ' + str(missing) if missing else ''}")
        a, b, n = v["start"], v["stop"], v["num"]
        for name, x in (("start", a), ("stop", b)):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise err(f"{name} must be a finite number, got {x!r}")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise err(f"num must be a whole number >= 1, got {n!r}")
        if n > MAX_POINTS:     # before the values are made
            raise err(f"num = {n}: more than {MAX_POINTS} points")
        if n > 1 and a == b:
            raise err(f"start = stop = {a!r} with num {n}: the same point {n} times")
        return [float(a)] if n == 1 else np.linspace(float(a), float(b), n).tolist()
    raise err(f"expected a list of values or {{start, stop, num}}, got {v!r}")


def _yaml_number_hint(v: Any) -> str:
    """YAML 1.1 (PyYAML) reads 1.0e5 as text; say so where it bites."""
    if isinstance(v, str):
        try:
            float(v)
        except ValueError:
            return ""
        return f" (YAML reads {v} as text: write it as 1.0e+5 or 100000.0)"
    return ""


def check_value(base: Scenario, key: str, value: Any) -> None:
    """Raise ParameterError if the parameter group refuses ``key = value`` on the
    scenario's own parameters (its ParamGroup validation, nothing else)."""
    sim_o, ctl_o = split_overrides({key: value})
    try:
        if sim_o:
            base.sim.with_overrides(sim_o)
        if ctl_o:
            base.control.replace(**ctl_o)
    except TypeError as exc:
        raise ParameterError(f"{key}: {exc}") from exc


# -- the grid ---------------------------------------------------------------------------

def grid(spec: Spec) -> Iterator[Point]:
    """Every point, lazily, row-major (the last axis varies fastest)."""
    keys = spec.keys
    for index, combo in enumerate(itertools.product(*(a.values for a in spec.axes))):
        params = tuple(zip(keys, combo))
        yield Point(index, point_id(params), params)


def pending(spec: Spec, done: set[str]) -> Iterator[Point]:
    """The points whose id is not in ``done``, lazily."""
    return (p for p in grid(spec) if p.id not in done)


def point_scenario(job: Job, point: Point, whole_schedule: bool = False) -> Scenario:
    """The scenario of one point: the grid values override the scenario's ``set`` and
    every schedule entry that sets the same parameter (times kept); the duration
    override drops the entries after it, unless ``whole_schedule`` (the final
    setpoints, whose gait the stability analysis studies, are the scenario's)."""
    params = point.overrides()
    sc = load(job.scenario, params) if SCHEDULE_SHAPERS & params.keys() else \
        _derive(_base(job.scenario), params)
    for entry in sc.schedule:
        for key in params.keys() & entry.changes.keys():
            entry.changes[key] = params[key]
    if job.duration is not None and not whole_schedule:
        sc.duration = job.duration
        sc.schedule = [e for e in sc.schedule if e.t <= sc.duration]
    return sc


#: parameters that shape the schedule itself (``hip_height`` is converted with them
#: when the file is read): a point that sets one is loaded from the file
SCHEDULE_SHAPERS = frozenset({"model.k0", "actuator.chi_min"})
_BASES: dict[tuple[str, int], Scenario] = {}


def _base(path: str) -> Scenario:
    """The scenario file as loaded without overrides, once per process (parsing the
    params file is ~40 ms, more than a short run)."""
    key = (path, os.stat(path).st_mtime_ns)
    if key not in _BASES:
        _BASES.clear()
        _BASES[key] = load(path)
    return _BASES[key]


def _derive(base: Scenario, params: dict[str, Any]) -> Scenario:
    """``load(path, params)`` from the loaded ``base``: the same steps in the same
    order (overrides after the file's ``set:``, each schedule entry validated on top),
    for parameters that do not shape the schedule (test_sweep checks it equals load)."""
    sim_o, ctl_o = split_overrides(params)
    try:
        sim = base.sim.with_overrides(sim_o) if sim_o else base.sim
        ctl = base.control.replace(**ctl_o) if ctl_o else base.control
        for e in base.schedule:
            e_sim, e_ctl = split_overrides(e.changes)
            sim.with_overrides(e_sim)
            ctl.replace(**e_ctl)
    except TypeError as exc:
        raise ParameterError(str(exc)) from exc
    schedule = [dataclasses.replace(e, changes=dict(e.changes)) for e in base.schedule]
    return dataclasses.replace(base, sim=sim, control=ctl, initial=dict(base.initial),
                               schedule=schedule)


# -- rows -------------------------------------------------------------------------------

def table_columns(keys: Sequence[str], stability: bool) -> list[str]:
    metric_cols = [m for m in METRIC_DOCS if stability or m != "spectral_radius"]
    return ["point_id", "index", *keys, *metric_cols]


def _settled(hops: list[metrics.Hop], setpoints, t_end: float, kind: str):
    """(final plateau of ``kind``, its settled hops), or (None, [])."""
    plats = metrics.plateaus(hops, setpoints, t_end, kind, settle_fraction=SETTLE_FRACTION)
    if not plats:
        return None, []
    p = plats[-1]
    ts = p.t_start + (1.0 - SETTLE_FRACTION) * (p.t_end - p.t_start)
    return p, [h for h in hops if h.t_touchdown >= ts and h.t_next_touchdown <= p.t_end]


def point_row(point: Point, hops: list[metrics.Hop], fall: metrics.Fall | None,
              setpoints: list[tuple[float, str, float]], t_end: float,
              diverged: str | None, spectral_radius: float | None = None,
              error: str | None = None) -> dict[str, Any]:
    """The table row of one point from the pieces any evaluator returns: its hops, its
    fall, its setpoint history, the time it ended and a divergence message."""
    nan = float("nan")
    t_stop = fall.t if fall is not None else t_end
    good = metrics.hops_until(hops, t_stop)
    sp, steady = _settled(good, setpoints, t_stop, "speed")
    hp, _ = _settled(good, setpoints, t_stop, "height")
    status = ("error" if error else "diverged" if diverged else
              "fell" if fall is not None else "ok")
    detail = error or diverged or (fall.describe() if fall is not None else "")
    row = {"point_id": point.id, "index": point.index, **point.overrides(),
           "status": status, "fell": fall is not None,
           "t_fall": fall.t if fall is not None else None,
           "fall_cause": fall.cause if fall is not None else None,
           "detail": " ".join(str(detail).split()),   # one line per row, whatever the text
           "hops": len(good),
           "speed_setpoint": sp.setpoint if sp else nan,
           "mean_speed": sp.setpoint + sp.mean_error if sp else nan,
           "speed_error": sp.mean_error if sp else nan,
           "height_setpoint": hp.setpoint if hp else nan,
           "apex_height_error": hp.mean_error if hp else nan,
           "max_abs_theta2": max((h.theta2_maxabs for h in steady), default=nan)}
    if spectral_radius is not None:
        row["spectral_radius"] = spectral_radius
    return row


def return_map_radius(sc: Scenario) -> float:
    """Spectral radius of the return map at the scenario's final setpoints, as
    ``hopper stability --sweep`` computes it (settle, then Newton); nan without a gait."""
    from hopper_sim.physics.sim import Simulator
    from hopper_sim.run import stability as st
    try:
        sim_p, ctl_p = st.final_setup(sc, dict(st.ANALYSIS_TICK))
        F = st.ReturnMap(sim_p, ctl_p)
        z0, _ = F.settle(Simulator(sim_p).resting_state())
        _, J, _ = st.fixed_point(F, z0, iterations=2)
    except (st.StabilityError, SimulationDiverged):
        return float("nan")
    return float(np.max(np.abs(np.linalg.eigvals(J))))


def evaluate_chunk(job: Job, points: Sequence[Point]) -> list[dict[str, Any]]:
    """The rows of a chunk of points: the only place a sweep runs simulations.

    The points run together in the batch engine (:func:`hopper_sim.run.batch.run_batch`,
    the closed loop ``hopper run`` uses, compiled: a point's row is that of its
    ``hopper run``), each until its fall (a row reads nothing after it, and a fallen
    body's tumbling costs more than hopping: Fig. 6's K1 0-0.4 ran 2.2-2.5x faster).
    A point that falls or diverges is a row that says so; a point
    whose values a parameter group refuses together (a cross-field check) is an
    ``error`` row.  Across cores only from the main thread: numba's thread pool must
    not be entered from two threads of one process, and a host that runs chunks on
    threads of its own (a Dask worker) brings its own parallelism.
    """
    from hopper_sim.run import batch
    rows: list[dict[str, Any] | None] = [None] * len(points)
    todo: list[tuple[int, Scenario]] = []
    for i, p in enumerate(points):
        try:
            todo.append((i, point_scenario(job, p)))
        except (ScenarioError, ParameterError) as exc:
            rows[i] = point_row(p, [], None, [], 0.0, None,
                                float("nan") if job.stability else None, error=str(exc))
    parallel = threading.current_thread() is threading.main_thread()
    try:
        results = batch.run_batch([sc for _, sc in todo], parallel=parallel, until_fall=True)
    except batch.BatchError as exc:      # a schedule the engine refuses: one row each
        results = [exc] * len(todo)
    for (i, _), r in zip(todo, results):
        p = points[i]
        radius = (return_map_radius(point_scenario(job, p, whole_schedule=True))
                  if job.stability else None)
        if isinstance(r, Exception):
            rows[i] = point_row(p, [], None, [], 0.0, None, radius, error=str(r))
        else:
            rows[i] = point_row(p, r.hops, r.fall, r.setpoints, r.t_end, r.diverged, radius)
    return [r for r in rows if r is not None]


def evaluate_chunk_timed(job: Job, points: Sequence[Point]) -> tuple[list[dict], float]:
    """:func:`evaluate_chunk` and its wall time [s] (for the executors' chunk sizing)."""
    t0 = time.perf_counter()
    rows = evaluate_chunk(job, points)
    return rows, time.perf_counter() - t0


# -- the table --------------------------------------------------------------------------

def format_cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)          # round-trips exactly; nan as 'nan'
    return str(v)


def read_done(path: Path, columns: list[str]) -> tuple[set[str], int]:
    """Ids of the complete rows of a table, and the byte length of those rows.

    A last line without its newline (the sweep was killed while writing it) is not
    complete: it is left out, and the caller truncates the file there."""
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    rows = list(csv.reader(io.StringIO(data[:end].decode())))
    if not rows:
        return set(), 0
    if rows[0] != columns:
        raise SweepError(f"{path}: its columns are not this spec's "
                         f"({', '.join(rows[0][:6])}, ...): another sweep's table")
    done: set[str] = set()
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(columns):
            raise SweepError(f"{path}:{n}: {len(row)} fields, expected {len(columns)}")
        done.add(row[0])
    return done, end


class ResultsTable:
    """The CSV table of a sweep, appended and flushed chunk by chunk."""

    def __init__(self, path: str | Path, columns: list[str], resume: bool):
        self.path = Path(path)
        self.columns = columns
        self.done: set[str] = set()
        if resume and self.path.exists():
            self.done, end = read_done(self.path, columns)
            if end == 0:
                self.path.unlink()
            else:
                os.truncate(self.path, end)
        elif self.path.exists():
            raise SweepError(f"{self.path} exists: pass --resume to complete it, or "
                             f"another --out")
        new = not self.path.exists()
        self._f = open(self.path, "a", newline="")
        self._w = csv.writer(self._f, lineterminator="\n")
        if new:
            self._w.writerow(columns)
            self._f.flush()

    def append(self, rows: Iterable[dict[str, Any]]) -> None:
        self._w.writerows([format_cell(r.get(c)) for c in self.columns] for r in rows)
        self._f.flush()

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> ResultsTable:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_columns(path: str | Path, names: Sequence[str]) -> dict[str, list[str]]:
    """Some columns of a table as strings (for the plots; rows read one at a time)."""
    out: dict[str, list[str]] = {n: [] for n in names}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            for n in names:
                out[n].append(row[n])
    return out
