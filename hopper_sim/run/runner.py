"""Headless runner: the simulator and the controller cores in one loop, no DDS.

Per tick k (sim time t_k): the controller reads the sensed sample s_k and
returns the command c_k, which the simulator holds over [t_k, t_k+1).  The
bag gets s_k on the sensor topics and c_k on /hopper/command, both stamped t_k
-- the same pairing the ROS lockstep mode produces (command stamp = the state
it answers).
"""
from __future__ import annotations

import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hopper_control.controller import HopperController
from hopper_control.sensing import Sensed
from hopper_sim.model.params import ModelParams
from hopper_sim.model.state import State
from hopper_sim.physics import integrator as ig
from hopper_sim.physics.sim import COL, RECORD_COLUMNS, Simulator
from hopper_sim.run.rundata import Run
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
    """Integrate a scenario headless; returns every sample of the run."""
    sim = Simulator(scenario.sim)
    sim.reset(initial_state(sim, scenario.initial))
    n = int(round(scenario.duration * scenario.sim.integrator.rate_hz))
    rec = np.empty((n, ig.R_SIZE))
    ctl = None if open_loop else HopperController(scenario.control, scenario.sim.model,
                                                  scenario.sim.actuator)
    setpoints: list[tuple[float, str, float]] = []
    if ctl is not None:
        for _key, kind in SETPOINT_KINDS.items():
            setpoints.append((sim.t, kind, float(getattr(scenario.control, kind))))
    schedule = list(scenario.schedule)
    next_i = 0
    next_t = schedule[0].t if schedule else float("inf")
    events: list[tuple[float, str]] = []
    sensed = Sensed()
    chi_hold = sim.state.chi
    sim.record_into(rec, 0)
    taus: list[float] = []
    chis: list[float] = []
    phases: list[int] = []
    t0 = time.perf_counter()
    dt = sim.dt
    report_every = max(n // 20, 1)
    update = ctl.update if ctl is not None else None
    add_tau, add_chi, add_phase = taus.append, chis.append, phases.append
    step = sim.step_record
    # row i as Python floats straight from rec's buffer (cheaper than
    # rec[i].tolist(), which first makes a view)
    read_row, row_bytes, buf = struct.Struct(f"{ig.R_SIZE}d").unpack_from, rec.strides[0], rec.data
    half = 0.5 * dt
    due = next_t - half     # schedule.is_due's rule, precomputed for the next entry
    for i in range(n):
        row = read_row(buf, i * row_bytes)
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
            nev = step(tau, chi, rec, i + 1)
            if nev:
                events.extend((e.t, e.kind) for e in sim.last_events(nev))
        if progress is not None and i % report_every == 0:
            progress(i / n)
    rec[:, ig.R_TAU] = taus
    wall = time.perf_counter() - t0
    # one copy, column-major: each named array is then contiguous (as the bag writer wants)
    cols = np.ascontiguousarray(rec.T)
    arrays = {name: cols[i] for i, name in enumerate(RECORD_COLUMNS)}
    arrays["contact"] = arrays["contact"].astype(np.uint8)
    if ctl is not None:
        arrays.update(cmd_tau=np.array(taus), cmd_chi=np.array(chis),
                      phase=np.array(phases, dtype=np.uint8))
    return Run(**arrays, setpoints=setpoints, scenario=scenario, wall_s=wall, sim_events=events)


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
