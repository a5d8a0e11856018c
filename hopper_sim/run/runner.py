"""Headless runner: the simulator and the controller cores in one loop, no DDS.

Per tick k (sim time t_k): the controller reads the sensed sample s_k and
returns the command c_k, which the simulator holds over [t_k, t_k+1).  The
bag gets s_k on the sensor topics and c_k on /hopper/command, both stamped t_k
-- the same pairing the ROS lockstep mode produces (command stamp = the state
it answers).
"""
from __future__ import annotations

import dataclasses
import struct
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from hopper_control.controller import HopperController
from hopper_control.sensing import Sensed
from hopper_sim.model.params import ModelParams
from hopper_sim.model.state import State
from hopper_sim.physics import integrator as ig
from hopper_sim.physics.sim import COL, RECORD_COLUMNS, SimulationDiverged, Simulator
from hopper_sim.run import metrics
from hopper_sim.run.rundata import CHUNK_TICKS, TICK_FIELDS, Run
from hopper_sim.run.scenario import Scenario, split_overrides
from hopper_sim.run.schedule import is_due
from hopper_sim.run.wire import sensed_from_row

COL_T = int(COL.t)   # the hot loop indexes a tuple: a plain int
SETPOINT_KINDS = {"control.speed": "speed", "control.height": "height",
                  "control.position": "position"}


def initial_state(sim: Simulator, initial: dict[str, float]) -> State:
    init = dict(initial)
    drop = float(init.pop("drop", 0.0))
    st = sim.resting_state() if init.pop("rest", 0) else sim.standing_state(drop=drop)
    if "chi" in init and "w" not in init:
        init["w"] = sim.params.model.k0 + init["chi"]
    return st.replace(**{k: float(v) for k, v in init.items()})


def run(scenario: Scenario, open_loop: bool = False,
        progress: Callable[[float], None] | None = None) -> Run:
    """Integrate a scenario headless; returns every sample of the run (the chunks of
    :func:`stream` joined: the same samples, whatever the chunk size)."""
    chunks = list(stream(scenario, open_loop, progress))
    return join(chunks, scenario)


def join(chunks: list[Run], scenario: Scenario | None = None) -> Run:
    """One Run of consecutive chunks (their ticks, setpoints and events in order)."""
    arrays = {name: None if getattr(chunks[0], name) is None else
              np.concatenate([getattr(c, name) for c in chunks]) for name in TICK_FIELDS}
    return Run(**arrays, setpoints=[s for c in chunks for s in c.setpoints],
               scenario=scenario if scenario is not None else chunks[0].scenario,
               wall_s=chunks[-1].wall_s, sim_events=[e for c in chunks for e in c.sim_events])


def stream(scenario: Scenario, open_loop: bool = False,
           progress: Callable[[float], None] | None = None,
           chunk_ticks: int = CHUNK_TICKS) -> Iterator[Run]:
    """Integrate a scenario headless, yielding it ``chunk_ticks`` samples at a time: memory
    is one chunk, whatever the duration.  Each chunk carries the setpoints and simulator
    events of its span (the first: the initial setpoints too) and, as ``wall_s``, the
    integration wall time so far.  A run that diverges yields its chunk up to the last
    good sample (with the command the failed tick took), then raises
    SimulationDiverged: a bag written chunk by chunk ends where the run did."""
    sim = Simulator(scenario.sim)
    sim.reset(initial_state(sim, scenario.initial))
    n = max(int(round(scenario.duration * scenario.sim.integrator.rate_hz)), 1)
    size = max(1, min(int(chunk_ticks), n))
    # row `size` takes the first sample of the next chunk (the chunk's last step writes it)
    rec = np.empty((size + 1, ig.R_SIZE))
    ctl = None if open_loop else HopperController(scenario.control, scenario.sim.model,
                                                  scenario.sim.actuator)
    setpoints: list[tuple[float, str, float]] = []
    if ctl is not None:
        for _key, kind in SETPOINT_KINDS.items():
            setpoints.append((sim.t, kind, float(getattr(scenario.control, kind))))
    schedule = list(scenario.schedule)
    next_i = 0
    next_t = schedule[0].t if schedule else float("inf")
    sensed = Sensed()
    chi_hold = sim.state.chi
    sim.record_into(rec, 0)
    wall = 0.0
    dt = sim.dt
    report_every = max(n // 20, 1)
    update = ctl.update if ctl is not None else None
    step = sim.step_record
    # row j as Python floats straight from rec's buffer (cheaper than
    # rec[j].tolist(), which first makes a view)
    read_row, row_bytes, buf = struct.Struct(f"{ig.R_SIZE}d").unpack_from, rec.strides[0], rec.data
    half = 0.5 * dt
    due = next_t - half     # schedule.is_due's rule, precomputed for the next entry
    for start in range(0, n, size):
        t0 = time.perf_counter()
        m = min(size, n - start)
        events: list[tuple[float, str]] = []
        taus: list[float] = []
        chis: list[float] = []
        phases: list[int] = []
        add_tau, add_chi, add_phase = taus.append, chis.append, phases.append
        diverged = None
        for j in range(m):
            i = start + j
            row = read_row(buf, j * row_bytes)
            t = row[COL_T]
            if t >= due:
                while next_i < len(schedule) and is_due(t, schedule[next_i].t, dt):
                    _apply(schedule[next_i].changes, sim, ctl, setpoints, t)
                    next_i += 1
                next_t = schedule[next_i].t if next_i < len(schedule) else float("inf")
                due = next_t - half
            if update is None:
                tau, chi = 0.0, chi_hold
            else:
                # through the message conversions, as the ROS controller node sees it
                tau, chi = update(sensed_from_row(row, sensed))
                add_phase(ctl.phase)
            add_tau(tau)
            add_chi(chi)
            if i + 1 < n:
                try:
                    nev = step(tau, chi, rec, j + 1)
                except SimulationDiverged as exc:
                    diverged, m = exc, j + 1      # samples 0..j are the run until then
                    break
                if nev:
                    events.extend((e.t, e.kind) for e in sim.last_events(nev))
            if progress is not None and i % report_every == 0:
                progress(i / n)
        rec[:m, ig.R_TAU] = taus
        # one copy, column-major: each named array is then contiguous (as the bag writer
        # wants); always a copy (for m = 1 the transpose counts as contiguous already)
        cols = np.array(rec[:m].T, order="C")
        arrays = {name: cols[k] for k, name in enumerate(RECORD_COLUMNS)}
        arrays["contact"] = arrays["contact"].astype(np.uint8)
        if ctl is not None:
            arrays.update(cmd_tau=np.array(taus), cmd_chi=np.array(chis),
                          phase=np.array(phases, dtype=np.uint8))
        rec[0] = rec[m]
        wall += time.perf_counter() - t0
        yield Run(**arrays, setpoints=setpoints, scenario=scenario, wall_s=wall,
                  sim_events=events)
        if diverged is not None:
            raise diverged
        setpoints = []


def _apply(changes: dict[str, Any], sim: Simulator, ctl: HopperController | None,
           setpoints: list, t: float) -> None:
    sim_o, ctl_o = split_overrides(changes)
    if sim_o:
        sim.set_params(sim.params.with_overrides(sim_o))
        if ctl is not None:
            ctl.set_model(sim.params.model, sim.params.actuator)
    if ctl is not None and ctl_o:
        ctl.set(**ctl_o)
        for key, kind in SETPOINT_KINDS.items():
            if key.split(".", 1)[1] in ctl_o:
                setpoints.append((t, kind, float(ctl_o[key.split(".", 1)[1]])))


def write_bag(run: Run, path: str | Path, storage: str = "mcap") -> int:
    """Write the run as a rosbag2; returns the number of messages."""
    from hopper_sim.run.bag import write_recording
    return write_recording(path, run, storage=storage)


def record_rows(run: Run, m: ModelParams | None = None) -> np.ndarray:
    """(N, len(RECORD_COLUMNS)) samples of a run in the simulator's record layout, as
    wire.sensed_from_row reads a row (foot velocity: ``Run.foot_velocity``, which needs ``m`` for a
    loaded run)."""
    dx0, dy0 = run.foot_velocity(m)
    cols = {"dx0": dx0, "dy0": dy0}
    missing = [c for c in RECORD_COLUMNS if c not in cols and getattr(run, c) is None]
    if missing:
        raise ValueError(f"the run has no {', '.join(missing)}")
    return np.column_stack([cols[c] if c in cols else getattr(run, c) for c in RECORD_COLUMNS])


#: the state a fall report shows of the last good sample (Run field or property names)
LAST_GOOD_FIELDS = ("t", "hip_y", "x2", "dx2", "theta1", "theta2")


class Tally:
    """What ``hopper run`` reports of a streamed run, reduced chunk by chunk (memory per
    hop, not per tick): the hops (metrics.HopCounter), the setpoints, the first fall
    (``Run.fall``, i.e. metrics.find_fall, per chunk) and the last good state before it."""

    def __init__(self, control: Any = None) -> None:
        self.control = control
        self.counter = metrics.HopCounter()
        self.setpoints: list[tuple[float, str, float]] = []
        self.fall: metrics.Fall | None = None
        self.last_good: dict[str, float] | None = None
        self.n = 0
        self.t_first = self.t_last = float("nan")
        self.wall_s = 0.0                            #: integration wall time so far [s]
        self._prev: dict[str, float] | None = None   # the previous chunk's last sample

    @property
    def hops(self) -> list[metrics.Hop]:
        return self.counter.hops

    def feed(self, chunk: Run) -> None:
        self.wall_s = chunk.wall_s
        if not chunk.n:
            self.setpoints += chunk.setpoints
            return
        hip_y = chunk.hip_y
        self.counter.feed(chunk.t, chunk.contact, hip_y, chunk.y0, chunk.dx2, chunk.theta2)
        self.setpoints += chunk.setpoints
        if self.fall is None:
            f = chunk.fall(self.control)
            if f is not None:
                if f.index > 0:
                    good = sample(chunk, f.index - 1)
                else:
                    good = self._prev
                self.last_good = good
                self.fall = dataclasses.replace(
                    f, index=f.index + self.n,
                    last_good_t=good["t"] if good is not None else float("nan"))
        if not self.n:
            self.t_first = float(chunk.t[0])
        self.n += chunk.n
        self.t_last = float(chunk.t[-1])
        self._prev = sample(chunk, chunk.n - 1)


def sample(run: Run, i: int) -> dict[str, float]:
    """Sample ``i`` of a run: its LAST_GOOD_FIELDS by name."""
    return {name: float(getattr(run, name)[i]) for name in LAST_GOOD_FIELDS}
