"""A delay line between a controller and the sim: how an output behaves when its
answers arrive late, as a loaded machine's round trip makes them (20 ms seen)."""
from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np

from hopper_control.sensing import Sensed
from hopper_sim.model.state import State
from hopper_sim.physics import integrator as ig
from hopper_sim.physics.columns import COL
from hopper_sim.physics.sim import Simulator
from hopper_sim.run.wire import sensed_from_row


def max_joint_rate(start: State, answer: Callable[[Sensed], tuple[float, float]],
                   delay_ticks: int, seconds: float) -> float:
    """Max |theta1'|, |theta2'| [rad/s] of a default hopper from ``start`` whose hip
    torque and actuator target are ``answer(sensed)`` of the state ``delay_ticks``
    ticks before (no torque, actuator at chi_min, until the first answer lands)."""
    sim = Simulator()
    sim.reset(start)
    chi_min = sim.params.actuator.chi_min
    rec = np.zeros((2, ig.R_SIZE))
    sim.record_into(rec, 0)
    line, sensed, worst = deque(), Sensed(), 0.0
    for _ in range(int(seconds * round(1.0 / sim.dt))):
        line.append(answer(sensed_from_row(rec[0].tolist(), sensed)))
        tau, chi = line.popleft() if len(line) > delay_ticks else (0.0, chi_min)
        sim.step_record(tau, chi, rec, 1)
        rec[0] = rec[1]
        worst = max(worst, abs(rec[0, COL.dtheta1]), abs(rec[0, COL.dtheta2]))
    return worst
