"""Physical limits on the inputs to the physics, and parameter values that are not quantities."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hopper_sim.model.params import ActuatorParams, IntegratorParams, ParameterError, SimParams
from hopper_sim.physics.sim import Simulator


def _stepped(tau: float, ticks: int = 50) -> np.ndarray:
    sim = Simulator()
    sim.reset(sim.resting_state())
    for _ in range(ticks):
        sim.step(tau, None)
    return sim.record_row().copy()


def test_the_hip_motor_saturates_at_tau_max() -> None:
    """1e6 N m would blow the model up in a few ticks; the motor gives tau_max of it."""
    lim = ActuatorParams().tau_max
    big, at_limit = _stepped(1e6), _stepped(lim)
    assert np.array_equal(big, at_limit)
    assert np.array_equal(_stepped(-1e6), _stepped(-lim))
    assert not np.array_equal(at_limit, _stepped(0.5 * lim))   # below the limit it acts


def test_saturation_on_the_hot_path_too() -> None:
    sim_a, sim_b = Simulator(), Simulator()
    rec_a, rec_b = np.empty((20, len(sim_a.record_row()))), np.empty((20, len(sim_a.record_row())))
    for sim, rec, tau in ((sim_a, rec_a, 1e9), (sim_b, rec_b, ActuatorParams().tau_max)):
        sim.reset(sim.resting_state())
        for i in range(20):
            sim.step_record(tau, 0.02, rec, i)
    assert np.array_equal(rec_a, rec_b)


@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan])
def test_an_integer_parameter_refuses_nonfinite_values(value: float) -> None:
    with pytest.raises(ParameterError, match="integrator.substeps.*finite"):
        IntegratorParams(substeps=value)


@pytest.mark.parametrize("value", [5e-324, -5e-324, 1e-310])
def test_subnormal_values_are_not_quantities(value: float) -> None:
    with pytest.raises(ParameterError, match="not a physical value"):
        ActuatorParams(accel=abs(value))
    with pytest.raises(ParameterError, match="not a physical value"):
        SimParams.from_ros_params({"model.g": value})


def test_zero_is_still_a_value() -> None:
    assert SimParams.from_ros_params({"model.g": 0.0}).model.g == 0.0
