"""Message conversions: round trips, and the runner's fused path is bit-identical."""
import math

import numpy as np

from hopper_control.sensing import Sensed
from hopper_sim.run.msgconv import (
    body_to_world,
    measurements,
    pitch_quaternion,
    quaternion_pitch,
    sensed_from_measurements,
    sensed_from_row,
    world_to_body,
)


def random_rows(n=500, seed=7):
    rng = np.random.default_rng(seed)
    rows = rng.normal(size=(n, 22))
    rows[:, 4] = rng.uniform(-3.0, 3.0, n)      # pitch over nearly the full circle
    rows[:, 21] = rng.integers(0, 2, n)
    return rows


def test_fused_path_is_bit_identical_to_the_message_path():
    # the lockstep-equals-headless guarantee rests on this
    for row in random_rows():
        a = sensed_from_measurements(measurements(row.tolist()))
        b = sensed_from_row(row.tolist(), Sensed())
        for k in Sensed.__slots__:
            assert getattr(a, k) == getattr(b, k), k


def test_round_trips_recover_the_values():
    for row in random_rows():
        th = row[4]
        qy, qw = pitch_quaternion(th)
        assert math.isclose(qy * qy + qw * qw, 1.0, rel_tol=0, abs_tol=1e-15)
        assert abs(quaternion_pitch(qy, qw) - th) < 1e-14
        vx, vz = body_to_world(*world_to_body(row[15], row[16], th), th)
        assert abs(vx - row[15]) < 1e-14 * (1 + abs(row[15]) + abs(row[16]))
        assert abs(vz - row[16]) < 1e-14 * (1 + abs(row[15]) + abs(row[16]))


def test_body_frame_twist_points_along_the_pitched_axes():
    # pitched forward by 90 deg, body x points down (-z): moving down is +x in base_link
    bx, bz = world_to_body(0.0, -1.0, math.pi / 2)
    assert abs(bx - 1.0) < 1e-15 and abs(bz) < 1e-15
