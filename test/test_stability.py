"""The apex-to-apex return map of the closed loop (hopper_sim.run.stability).

Checked here: the fixed point is one (F(z*) = z*), the multipliers do not depend
on the finite-difference step, and they predict what an ordinary run does -- the
per-hop decay of a small error in a 1 kHz ``runner.run`` (not the return map's own
loop) matches the spectral radius where the dominant multiplier is real.  Plus the
paper's gains that the multipliers settle (Fig. 6's window of K1, Fig. 7's K_pos).
The gaits used hop in place, where the settled gait is the exactly symmetric hop
and each analysis takes a few seconds.
"""
from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from hopper_sim.app.cli import main
from hopper_sim.physics.sim import COL
from hopper_sim.run.runner import record_rows, run
from hopper_sim.run.scenario import load
from hopper_sim.run.stability import STEP, STEPS, ReturnMap, analyse, final_setup, sweep

#: Fig. 6's Method 1 gains with K1 inside the stable window, where the dominant
#: multiplier is real (a flip: the error changes sign every hop) and well clear of
#: the next one
DECAY = (("control.K1", 0.29),)


@functools.cache
def _analyse(name: str, overrides: tuple = (), steps: tuple = (STEP,)):
    d = dict(overrides)
    return analyse(load(name, d), d, steps=steps)


def test_fixed_point_is_a_fixed_point_and_multipliers_converge_with_the_step():
    res = _analyse("fig6", DECAY, STEPS)
    assert res.names == ["y0", "theta1", "theta2", "w", "dx0", "dtheta1", "dtheta2", "dw"]
    # F(z*) = z* to the integration's accuracy, far below the FD steps (>= 1e-3)
    assert res.residual < 1e-6, res.residual
    # hopping in place: the symmetric hop (horizontal coordinates zero)
    fp = dict(zip(res.names, res.fixed_point))
    for k in ("theta1", "theta2", "dx0", "dtheta1", "dtheta2"):
        assert abs(fp[k]) < 1e-9, (k, fp[k])
    # the step-size study: the three largest multipliers (the flip mode at -0.83 and
    # a pair at 0.51, all horizontal) within 2e-3 across h = 1e-2 ... 1e-3.  The
    # vertical mode (height control, ~ -0.45) is resolved only to +-0.1 at this tick
    # (the thrust is computed on the tick after BOTTOM: a jump as BOTTOM crosses a
    # tick), so it is only checked to stay well inside.
    def top(m, k=3):
        return m[np.argsort(-np.abs(m))][:k]
    ref = top(res.study[STEP])
    for h, m in res.study.items():
        assert np.max(np.abs(np.sort_complex(top(m)) - np.sort_complex(ref))) < 2e-3, (h, m)
        assert np.sort(np.abs(m))[-4] < 0.6, (h, m)


def _tops_1khz(r) -> np.ndarray:
    """Rows of an ordinary run at the tick before each TOP (flight, dy2 turning negative)."""
    c = r.contact > 0
    dy2 = r.dy2
    i = np.flatnonzero(~c[:-1] & ~c[1:] & (dy2[:-1] >= 0.0) & (dy2[1:] < 0.0))
    return record_rows(r)[i]


#: the coordinates odd under the mirror x -> -x: at the symmetric hop in place the
#: Jacobian splits into this block and the vertical one (y0, w, dw)
HORIZONTAL = ["theta1", "theta2", "dx0", "dtheta1", "dtheta2"]


def test_decay_in_an_ordinary_run_matches_the_spectral_radius():
    res = _analyse("fig6", DECAY, STEPS)
    lam = res.multipliers[res.dominant]
    assert abs(lam.imag) < 1e-9 and lam.real < 0.0, lam          # a real flip mode
    second = np.sort(np.abs(res.multipliers))[-2]
    assert second < 0.7 * abs(lam)                               # well separated
    # the ordinary run: the scenario's loop at its 1 kHz tick (runner.run), gravity
    # on from the start, dropped upright but for a small body-angle error
    sc = load("fig6", dict(DECAY))
    sc.sim = final_setup(sc)[0]
    sc.schedule = []
    sc.initial = {"drop": 0.3, "theta2": 0.02}
    sc.duration = 14.0
    rows = _tops_1khz(run(sc))
    # project the error at each TOP on the dominant mode (its left eigenvector in the
    # horizontal block): the other modes drop out, so c_k+1 / c_k -> lambda.  The
    # vertical block is left out: its fixed point differs between the 1 kHz run and
    # the 10 kHz analysis by ~1e-3, which a projection would keep as an offset.
    idx = [res.names.index(n) for n in HORIZONTAL]
    w, V = np.linalg.eig(res.jacobian[np.ix_(idx, idx)].T)
    left = V[:, int(np.argmin(np.abs(w - lam)))].real
    c = np.array([[row[COL[n]] for n in HORIZONTAL] for row in rows]) @ left
    ratios = c[3:12] / c[2:11]                  # after the drop's transient, above noise
    assert np.all(ratios < 0.0), c              # flips every hop, as lambda < 0
    decay = float(np.exp(np.mean(np.log(np.abs(ratios)))))
    # measured 0.830 against 0.831
    assert decay == pytest.approx(res.spectral_radius, rel=0.10), (decay, ratios, lam)


def test_fig6_printed_k1_unstable_and_the_window_of_k1():
    # Method 1 at Fig. 6's K2 = 0.3, K3 = 0.1: the gait in place is stable only for
    # K1 in ~(0.19, 0.31) s (docs/figures/fig06_spectral_radius.png: crossings at
    # 0.188 and 0.306); the printed 0.05 has a complex pair at |.| = 1.60, an
    # oscillation that grows 60 % per hop.  The scenario's 0.25 is near the middle.
    _, pts = sweep(load("fig6"), "control.K1", [0.05, 0.18, 0.25, 0.32])
    rho = {p.value: p.spectral_radius for p in pts}
    assert rho[0.05] > 1.4
    dom = pts[0].multipliers[int(np.argmax(np.abs(pts[0].multipliers)))]
    assert abs(dom.imag) > 0.5                                   # an oscillation
    assert rho[0.18] > 1.0 and rho[0.32] > 1.0
    assert rho[0.25] < 0.8
    for p in pts:
        assert p.residual < 1e-6                                  # the same symmetric hop


def test_fig7_position_gain_from_the_multipliers():
    # Fig. 7 at the printed K1 = 0.18: eq. (23)'s K (not printed) chosen where the
    # spectral radius of the gait at x2_d is least (fig7.yaml): 0.87 at the default
    # K = 0.3 1/s (a slow real position mode), ~0.725 at the chosen 0.55, rising
    # again beyond (0.87 at 0.75).
    _, pts = sweep(load("fig7"), "control.K_pos", [0.3, 0.55, 0.75])
    rho = [p.spectral_radius for p in pts]
    assert rho[1] < 0.75 and rho[1] < rho[0] - 0.1 and rho[1] < rho[2] - 0.1, rho
    slow = pts[0].multipliers[int(np.argmax(np.abs(pts[0].multipliers)))]
    assert abs(slow.imag) < 1e-9 and 0.8 < slow.real < 0.95, slow


def test_translation_and_memory_coordinates_by_method():
    # position control keeps x2 (eq. 23 depends on it); methods 2 and 3 carry T_st;
    # method 3's theta2_d rule carries theta2_d and the body angle summed since LIFT-OFF
    sc = load("fig7")
    assert ReturnMap(*final_setup(sc)).names[0] == "x2"
    sc = load("fig13")
    names = ReturnMap(*final_setup(sc)).names
    assert names[-3:] == ["T_st", "theta2_d", "th2_mean"] and "x2" not in names


def test_cli_json(tmp_path):
    out = tmp_path / "fig6.json"
    rc = main(["stability", "fig6", "--json", str(out)])
    assert rc == 0                                           # stable: exit 0
    doc = json.loads(out.read_text())
    for key in ("fixed_point", "multipliers", "spectral_radius", "stable"):
        assert key in doc
    assert doc["stable"] is True and doc["spectral_radius"] < 1.0
    assert set(doc["fixed_point"]) == set(doc["coordinates"])
    assert all(len(m) == 2 for m in doc["multipliers"])
    assert max(np.hypot(*m) for m in doc["multipliers"]) == pytest.approx(
        doc["spectral_radius"], rel=1e-12)
    assert len(doc["step_study"]) == len(STEPS)
