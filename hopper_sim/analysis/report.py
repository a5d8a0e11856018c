"""Metrics of a run per hop and per setpoint plateau: table, CSV, JSON and an HTML page.

Built on hopper_sim.run.metrics: hops come from ``metrics.hops`` (apex heights,
stance / flight time, speeds, body angle) and are extended with the BOTTOM /
TOP times, the touchdown leg angle, the body angle range and the vertical
energy (eq. 7, hopper_sim.model.energy) around TOUCHDOWN and LIFT-OFF; the errors of
a plateau come from ``metrics.plateaus`` (steady = hops in its second half,
height = foot apex) and are extended with a settling time.

Energy around the events (the paper's primary losses, eqs. 8 and 10, happen
there; the model's compliant ground spreads the touchdown loss over the impact):

* ``e_before_td``: last flight sample before TOUCHDOWN;
* ``e_after_td``: at BOTTOM (impact over, thrust not yet begun);
* ``e_before_lo``: last stance sample before LIFT-OFF;
* ``e_after_lo``: at TOP (leg caught up with the body, stop vibration decayed).
"""
from __future__ import annotations

import csv
import html
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from hopper_sim.analysis.derived import vertical_energy_at
from hopper_sim.model.params import ModelParams
from hopper_sim.run import metrics
from hopper_sim.run.rundata import Run

#: settling bands: a plateau has settled once every later hop is within these
SPEED_TOL = 0.1    # m/s, hop mean speed
HEIGHT_TOL = 0.05  # m, foot apex


@dataclass(frozen=True)
class HopRow:
    hop: int
    t_touchdown: float
    t_bottom: float
    t_liftoff: float
    t_top: float
    t_next_touchdown: float
    stance_time: float       #: s
    flight_time: float       #: s
    apex_hip: float          #: m, max hip elevation in the flight
    apex_foot: float         #: m, max foot elevation in the flight
    touchdown_angle: float   #: rad, leg angle theta1 at TOUCHDOWN
    touchdown_speed: float   #: m/s, x2' at TOUCHDOWN
    mean_speed: float        #: m/s, mean x2' over the stride
    theta2_min: float        #: rad, body angle range over the stride
    theta2_max: float
    theta2_maxabs: float
    e_before_td: float       #: J, vertical energy (eq. 7), see module doc
    e_after_td: float
    e_before_lo: float
    e_after_lo: float

    @property
    def loss_td(self) -> float:
        return self.e_before_td - self.e_after_td

    @property
    def loss_lo(self) -> float:
        return self.e_before_lo - self.e_after_lo


@dataclass(frozen=True)
class PlateauRow:
    plateau: int
    t_start: float
    t_end: float
    speed_setpoint: float
    height_setpoint: float
    position_setpoint: float
    hops: int                 #: complete hops in the plateau
    steady_hops: int          #: hops in its second half (the errors' basis)
    speed_mean_err: float     #: m/s, hop mean speed - setpoint
    speed_rms_err: float
    speed_settling: float     #: s from t_start until hops stay within SPEED_TOL (NaN: never,
    #: or the speed setpoint did not change at t_start)
    height_mean_err: float    #: m, foot apex - setpoint
    height_rms_err: float
    height_settling: float    #: s, as speed with HEIGHT_TOL
    position_mean_err: float  #: m, stride-mean x2 - setpoint (NaN without position control)
    position_rms_err: float
    theta2_maxabs: float      #: rad, max |theta2| over the plateau's hops


@dataclass
class Report:
    run: Run
    hops: list[HopRow]
    plateaus: list[PlateauRow]
    model: ModelParams
    fall: metrics.Fall | None = None            #: Run.fall: the first sample past a limit
    last_good: dict[str, float] | None = None   #: the state of the sample before it

    def as_dict(self) -> dict[str, Any]:
        r = self.run
        return _clean({
            "bag": r.path, "storage": r.storage, "messages": r.message_count,
            "ticks": r.n, "t_start": float(r.t[0]), "t_end": float(r.t[-1]),
            "truncated": None if r.recovery is None else {
                **asdict(r.recovery), "description": r.recovery.describe()},
            "events": {n: r.events.times(n).round(6).tolist() for n in r.events.NAMES},
            "setpoints": [{"t": t, "kind": k, "value": v} for t, k, v in r.setpoints],
            "model": self.model.as_dict(),
            "summary": self.summary(),
            "hops": [{**asdict(h), "loss_td": h.loss_td, "loss_lo": h.loss_lo}
                     for h in self.hops],
            "plateaus": [asdict(p) for p in self.plateaus],
            "fall": None if self.fall is None else {
                **asdict(self.fall), "description": self.fall.describe(),
                "last_good_state": self.last_good},
        })

    def summary(self) -> dict[str, float]:
        hs = self.hops[1:] or self.hops   # the first hop starts from rest
        if not hs:
            return {"hops": 0}
        col = lambda name: np.array([getattr(h, name) for h in hs], float)
        return {"hops": len(self.hops), "stance_time_mean": float(np.mean(col("stance_time"))),
                "flight_time_mean": float(np.mean(col("flight_time"))),
                "apex_foot_mean": float(np.mean(col("apex_foot"))),
                "loss_td_mean": float(np.nanmean(col("e_before_td") - col("e_after_td")))
                if np.isfinite(col("e_after_td")).any() else math.nan,
                "loss_lo_mean": float(np.nanmean(col("e_before_lo") - col("e_after_lo")))
                if np.isfinite(col("e_after_lo")).any() else math.nan,
                "theta2_maxabs": float(np.max(col("theta2_maxabs")))}


def _clean(obj: Any) -> Any:
    """NaN / inf -> None, numpy scalars -> Python, recursively (strict JSON)."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


# --------------------------------------------------------------------- hops
def hop_rows(run: Run, model: ModelParams) -> list[HopRow]:
    """Every complete hop of the run (see the module doc for the energy samples)."""
    base = run.hops()
    if not base:
        return []
    t = run.t
    i0 = np.searchsorted(t, [h.t_touchdown for h in base])
    i1 = np.searchsorted(t, [h.t_liftoff for h in base])
    i2 = np.searchsorted(t, [h.t_next_touchdown for h in base])
    ev = run.events

    def first_in(events: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        j = np.searchsorted(events, lo)
        cand = events[np.clip(j, 0, max(len(events) - 1, 0))] if len(events) else np.full(
            len(lo), -1)
        return np.where((j < len(events)) & (cand < hi), cand, -1)

    ib = first_in(ev.bottom, i0, i1)
    it = first_in(ev.top, i1, i2)
    e = vertical_energy_at(run, np.concatenate([i0 - 1, ib, i1 - 1, it]), model).reshape(4, -1)
    e[1][ib < 0] = np.nan
    e[3][it < 0] = np.nan
    nan_t = lambda i: float(t[i]) if i >= 0 else math.nan
    rows = []
    for k, h in enumerate(base):
        th2 = run.theta2[i0[k]:i2[k]]
        rows.append(HopRow(
            hop=k, t_touchdown=h.t_touchdown, t_bottom=nan_t(ib[k]), t_liftoff=h.t_liftoff,
            t_top=nan_t(it[k]), t_next_touchdown=h.t_next_touchdown,
            stance_time=h.stance_time, flight_time=h.flight_time, apex_hip=h.apex_hip,
            apex_foot=h.apex_foot, touchdown_angle=float(run.theta1[i0[k]]),
            touchdown_speed=h.touchdown_speed, mean_speed=h.mean_speed,
            theta2_min=float(th2.min()), theta2_max=float(th2.max()),
            theta2_maxabs=h.theta2_maxabs, e_before_td=float(e[0][k]),
            e_after_td=float(e[1][k]), e_before_lo=float(e[2][k]), e_after_lo=float(e[3][k])))
    return rows


# ------------------------------------------------------------------ plateaus
def settling_time(hops: Sequence[metrics.Hop], values: Sequence[float], setpoint: float,
                  tol: float, t_start: float) -> float:
    """Time from ``t_start`` to the touchdown of the first hop after which every hop's value
    stays within ``tol`` of ``setpoint``; NaN when the last hop is outside (never settled)."""
    ok = np.abs(np.asarray(values, float) - setpoint) <= tol
    if not len(ok) or not ok[-1]:
        return math.nan
    bad = np.flatnonzero(~ok)
    first = int(bad[-1]) + 1 if bad.size else 0
    return float(hops[first].t_touchdown - t_start)


def plateau_rows(run: Run, hops: list[metrics.Hop] | None = None,
                 speed_tol: float = SPEED_TOL, height_tol: float = HEIGHT_TOL
                 ) -> list[PlateauRow]:
    """One row per interval between setpoint changes (of any kind)."""
    hops = run.hops() if hops is None else hops

    def stride_x2(h: metrics.Hop) -> float:
        return float(np.mean(run.x2[run.window(h.t_touchdown, h.t_next_touchdown)]))

    return plateau_table(hops, run.setpoints, float(run.t[0]), float(run.t[-1]),
                         speed_tol, height_tol, stride_x2)


def plateau_table(hops: list[metrics.Hop], setpoints: list[tuple[float, str, float]],
                  t_first: float, t_end: float, speed_tol: float = SPEED_TOL,
                  height_tol: float = HEIGHT_TOL,
                  stride_x2: Any = None) -> list[PlateauRow]:
    """:func:`plateau_rows` from the hops and setpoints alone (a streamed run keeps no
    arrays): the position errors need ``stride_x2(hop)``, the stride's mean x2, else NaN."""
    sps = sorted(setpoints, key=lambda s: s[0])
    times = sorted({s[0] for s in sps if s[0] < t_end})
    if not times or times[0] > t_first:
        times = [t_first] + times
    pos_control = stride_x2 is not None and sum(k == "position" for _, k, _ in sps) > 1
    rows = []
    for j, t0 in enumerate(times):
        t1 = times[j + 1] if j + 1 < len(times) else t_end
        active = {}
        for ts, k, v in sps:
            if ts <= t0 + 1e-12:
                active[k] = v
        sel = [h for h in hops if h.t_touchdown >= t0 and h.t_next_touchdown <= t1]
        changed = {k for ts, k, _ in sps if abs(ts - t0) <= 1e-9} if j else set(active)
        res: dict[str, Any] = {}
        for kind, tol in (("speed", speed_tol), ("height", height_tol)):
            if kind not in active:
                res[kind] = (math.nan, math.nan, math.nan, 0, math.nan)
                continue
            p = metrics.plateaus(hops, [(t0, kind, active[kind])], t1, kind)[0]
            vals = [h.mean_speed if kind == "speed" else h.apex_foot for h in sel]
            settle = settling_time(sel, vals, active[kind], tol, t0) if kind in changed \
                else math.nan
            res[kind] = (p.mean_error, p.rms_error, settle, p.steady_hops, p.theta2_maxabs)
        pm = pr = math.nan
        if pos_control and "position" in active:
            steady = [h for h in sel if h.t_touchdown >= t0 + 0.5 * (t1 - t0)]
            if steady:
                err = np.array([stride_x2(h) for h in steady]) - active["position"]
                pm, pr = float(err.mean()), float(np.sqrt(np.mean(err ** 2)))
        th = max((h.theta2_maxabs for h in sel), default=math.nan)
        rows.append(PlateauRow(
            plateau=j, t_start=t0, t_end=t1, speed_setpoint=active.get("speed", math.nan),
            height_setpoint=active.get("height", math.nan),
            position_setpoint=active.get("position", math.nan), hops=len(sel),
            steady_hops=max(res["speed"][3], res["height"][3]),
            speed_mean_err=res["speed"][0], speed_rms_err=res["speed"][1],
            speed_settling=res["speed"][2], height_mean_err=res["height"][0],
            height_rms_err=res["height"][1], height_settling=res["height"][2],
            position_mean_err=pm, position_rms_err=pr, theta2_maxabs=float(th)))
    return rows


def build(run: Run, model: ModelParams | None = None, control: Any = None) -> Report:
    """The report of a run; the fall limits from ``control`` (ControllerParams), else
    the run's scenario, else the defaults (``Run.fall``)."""
    from hopper_sim.analysis.derived import load_model
    from hopper_sim.run.runner import sample

    model = model or load_model()
    fall = run.fall(control)
    good = sample(run, fall.index - 1) if fall is not None and fall.index > 0 else None
    return Report(run, hop_rows(run, model), plateau_rows(run), model, fall, good)


# ------------------------------------------------------------------- output
_HOP_COLS = [("hop", "{:d}"), ("t_touchdown", "{:.3f}"), ("stance_time", "{:.3f}"),
             ("flight_time", "{:.3f}"), ("apex_hip", "{:.3f}"), ("apex_foot", "{:.3f}"),
             ("touchdown_angle", "{:+.3f}"), ("mean_speed", "{:+.3f}"),
             ("theta2_min", "{:+.3f}"), ("theta2_max", "{:+.3f}"),
             ("e_before_td", "{:.1f}"), ("e_after_td", "{:.1f}"), ("e_before_lo", "{:.1f}"),
             ("e_after_lo", "{:.1f}")]
_HOP_HEAD = {"hop": "hop", "t_touchdown": "t_TD", "stance_time": "stance", "flight_time": "flight",
             "apex_hip": "apex_hip", "apex_foot": "apex_foot", "touchdown_angle": "th1_TD",
             "mean_speed": "v_mean", "theta2_min": "th2_min", "theta2_max": "th2_max",
             "e_before_td": "E<TD", "e_after_td": "E>TD", "e_before_lo": "E<LO",
             "e_after_lo": "E>LO"}
_PL_COLS = [("plateau", "{:d}"), ("t_start", "{:.2f}"), ("t_end", "{:.2f}"),
            ("speed_setpoint", "{:+.2f}"), ("height_setpoint", "{:.3f}"), ("hops", "{:d}"),
            ("speed_mean_err", "{:+.3f}"), ("speed_rms_err", "{:.3f}"),
            ("speed_settling", "{:.2f}"), ("height_mean_err", "{:+.3f}"),
            ("height_rms_err", "{:.3f}"), ("height_settling", "{:.2f}"),
            ("theta2_maxabs", "{:.3f}")]
_PL_HEAD = {"plateau": "#", "t_start": "t0", "t_end": "t1", "speed_setpoint": "v_d",
            "height_setpoint": "H_d", "hops": "hops", "speed_mean_err": "v_err",
            "speed_rms_err": "v_rms", "speed_settling": "v_settle",
            "height_mean_err": "H_err", "height_rms_err": "H_rms",
            "height_settling": "H_settle", "theta2_maxabs": "|th2|max"}


def _fmt(value: Any, spec: str) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return "-"
    return spec.format(value)


def _table(rows: Sequence[Any], cols: list[tuple[str, str]], head: dict[str, str]) -> list[str]:
    cells = [[head[c] for c, _ in cols]] + [[_fmt(getattr(r, c), f) for c, f in cols]
                                           for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(cols))]
    return ["  ".join(s.rjust(w) for s, w in zip(row, widths)) for row in cells]


#: the hop columns of the one metrics table of ``hopper run`` and ``hopper analyze``:
#: attributes both metrics.Hop and HopRow have
_TABLE_HOP_COLS = [("t_touchdown", "{:.3f}"), ("stance_time", "{:.3f}"),
                   ("flight_time", "{:.3f}"), ("apex_hip", "{:.3f}"), ("apex_foot", "{:.3f}"),
                   ("touchdown_speed", "{:+.3f}"), ("mean_speed", "{:+.3f}"),
                   ("theta2_maxabs", "{:.3f}")]
_TABLE_HOP_HEAD = {**_HOP_HEAD, "touchdown_speed": "v_TD", "theta2_maxabs": "|th2|max"}


def describe_fall(fall: metrics.Fall, last_good: dict[str, float] | None) -> str:
    """``FELL at t = ... s (...); last good state at t = ...: hip ... m, ...``."""
    text = "FELL " + fall.describe().removeprefix("fell ")
    if last_good:
        text += (f": hip {last_good['hip_y']:.3f} m, x2 {last_good['x2']:+.3f} m, "
                 f"x2' {last_good['dx2']:+.3f} m/s, theta1 {last_good['theta1']:+.3f} rad, "
                 f"theta2 {last_good['theta2']:+.3f} rad")
    return text


def format_metrics(hops: Sequence[Any], plateaus: Sequence[PlateauRow],
                   fall: metrics.Fall | None = None, last_good: dict[str, float] | None = None,
                   max_hops: int = 15) -> str:
    """The one metrics table (``hopper run`` and ``hopper analyze`` print the same): the
    hops (metrics.Hop or HopRow; every k-th when many), the setpoint plateaus, the fall."""
    lines = []
    rows = [_Numbered(i, h) for i, h in enumerate(hops)]
    if rows:
        steady = rows[1:] or rows          # the first hop starts from rest
        mean = lambda name: float(np.mean([getattr(r, name) for r in steady]))
        step = max(1, math.ceil(len(rows) / max_hops))
        lines.append(f"{len(rows)} hops" + (f" (one in {step} shown)" if step > 1 else "")
                     + f"; mean stance {mean('stance_time'):.3f} s, flight "
                     f"{mean('flight_time'):.3f} s, foot apex {mean('apex_foot'):.3f} m")
        lines += _table(rows[::step], [("hop", "{:d}")] + _TABLE_HOP_COLS, _TABLE_HOP_HEAD)
    else:
        lines.append("no complete hop")
    lines.append("")
    lines.append(f"{len(plateaus)} setpoint plateaus (errors over the second half; "
                 f"settled within {SPEED_TOL} m/s, {HEIGHT_TOL} m)")
    lines += _table(plateaus, _PL_COLS, _PL_HEAD)
    if fall is not None:
        lines += ["", describe_fall(fall, last_good)]
    return "\n".join(lines)


class _Numbered:
    """A hop with its index as ``hop`` (metrics.Hop has none)."""

    def __init__(self, i: int, h: Any) -> None:
        self.hop, self._h = i, h

    def __getattr__(self, name: str) -> Any:
        return getattr(self._h, name)


def format_table(rep: Report, max_hops: int = 15) -> str:
    """The run's summary, the one metrics table (:func:`format_metrics`) and the energy
    lost at the events (eq. 7; per hop in hops.csv)."""
    s = rep.summary()
    lines = [rep.run.summary(), "", format_metrics(rep.hops, rep.plateaus, rep.fall,
                                                   rep.last_good, max_hops)]
    if rep.hops:
        lines.append(f"energy lost at TD {s['loss_td_mean']:.2f} J, at LO "
                     f"{s['loss_lo_mean']:.2f} J per hop (eq. 7; every hop in hops.csv)")
    return "\n".join(lines)


def write_csv(rows: Sequence[Any], path: Path) -> Path:
    if not rows:
        path.write_text("")
        return path
    names = [f.name for f in fields(rows[0])]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for r in rows:
            w.writerow(["" if isinstance(v, float) and not math.isfinite(v) else
                        (f"{v:.9g}" if isinstance(v, float) else v)
                        for v in (getattr(r, n) for n in names)])
    return path


def write_outputs(rep: Report, out_dir: str | Path) -> dict[str, Path]:
    """hops.csv, plateaus.csv and metrics.json in ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"hops_csv": write_csv(rep.hops, out / "hops.csv"),
             "plateaus_csv": write_csv(rep.plateaus, out / "plateaus.csv")}
    p = out / "metrics.json"
    p.write_text(json.dumps(rep.as_dict(), indent=1, allow_nan=False))
    files["json"] = p
    return files


# --------------------------------------------------------------------- HTML
_CSS = """body{font-family:Georgia,serif;max-width:1100px;margin:2em auto;color:#111}
h1{font-size:1.4em}h2{font-size:1.15em;border-bottom:1px solid #999;margin-top:1.6em}
table{border-collapse:collapse;font:12px/1.3 monospace}td,th{padding:2px 7px;text-align:right;
border-bottom:1px solid #ddd}th{background:#f2f2f2}
.figs{display:grid;grid-template-columns:repeat(auto-fill,minmax(480px,1fr));gap:1em}
.figs img{width:100%;border:1px solid #ddd}.figs .wide{grid-column:1/-1}
.warn{background:#fff3cd;padding:.5em 1em;border:1px solid #e0c060}
.scroll{max-height:28em;overflow:auto}figure{margin:0}figcaption{font-size:.85em;color:#444}"""

CAPTIONS = {
    "vertical": "Figs. 2 / 5 - vertical hopping: elevation of hip (top), foot (middle; "
                "desired height stippled) and length of the leg actuator (bottom).",
    "phase": "Fig. 3 - phase plot of the last 2 s: body altitude against vertical velocity, "
             "the four events where the curve crosses the axes; counterclockwise.",
    "energy": "Fig. 4 - vertical energy over two hops: total, kinetic, gravitational and "
              "elastic potential; TOUCHDOWN and LIFT-OFF dotted.",
    "horizontal": "Figs. 6, 7, 10, 11, 13 - body position, forward speed (desired stippled), "
                  "body angle and leg angle.",
    "cartoon": "Fig. 12 - paths of hip and foot, 20 ms/dot, stick figure every 0.6 s.",
    "animation": "Animation: stick figure, ground, CG print of the last stance, phase.",
}


def _html_table(rows: Sequence[Any], cols: list[tuple[str, str]], head: dict[str, str]) -> str:
    th = "".join(f"<th>{html.escape(head[c])}</th>" for c, _ in cols)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(getattr(r, c), f))}</td>"
                                    for c, f in cols) + "</tr>" for r in rows)
    return f"<table><tr>{th}</tr>{body}</table>"


def write_html(rep: Report, out_dir: str | Path, figures: dict[str, list[Path]],
               extra: Iterable[Path] = (), title: str | None = None) -> Path:
    """index.html with every figure and the metric tables (files linked relatively)."""
    out = Path(out_dir)
    run = rep.run
    title = title or f"hopper analysis: {run.name}"
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
             f"</title><style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>",
             f"<p>{html.escape(run.summary())}</p>"]
    if run.recovery is not None:
        parts.append(f"<p class='warn'>Truncated bag: {html.escape(run.recovery.describe())}"
                     f" ({html.escape('; '.join(run.recovery.reasons))})</p>")
    if rep.fall is not None:
        parts.append(f"<p class='warn'><b>{html.escape(describe_fall(rep.fall, rep.last_good))}"
                     "</b></p>")
    parts.append("<p>Data: <a href='metrics.json'>metrics.json</a>, "
                 "<a href='hops.csv'>hops.csv</a>, <a href='plateaus.csv'>plateaus.csv</a></p>")
    parts.append("<h2>Setpoint plateaus</h2>")
    parts.append(f"<p>Errors over each plateau's second half; settling: every later hop within "
                 f"{SPEED_TOL} m/s (speed) / {HEIGHT_TOL} m (foot apex), counted for the "
                 "setpoint that changed.</p>")
    parts.append(_html_table(rep.plateaus, _PL_COLS, _PL_HEAD))
    parts.append("<h2>Figures</h2><p>Click a figure for full size.</p><div class='figs'>")
    for name, files in figures.items():
        png = next((f for f in files if f.suffix in (".png", ".gif")), files[0])
        links = " ".join(f"<a href='{html.escape(f.name)}'>{f.suffix[1:]}</a>" for f in files)
        wide = " class='wide'" if name == "cartoon" else ""
        parts.append(f"<figure{wide}><a href='{html.escape(png.name)}'><img "
                     f"src='{html.escape(png.name)}' alt='{name}'></a>"
                     f"<figcaption>{html.escape(CAPTIONS.get(name, name))} [{links}]"
                     "</figcaption></figure>")
    for f in extra:
        parts.append(f"<figure><img src='{html.escape(f.name)}' alt='{f.stem}'><figcaption>"
                     f"{html.escape(CAPTIONS['animation'])} [<a href='{html.escape(f.name)}'>"
                     f"{f.suffix[1:]}</a>]</figcaption></figure>")
    parts.append(f"</div><h2>Hops ({len(rep.hops)})</h2><p>Energies: vertical energy (eq. 7) "
                 "before TOUCHDOWN / at BOTTOM, before LIFT-OFF / at TOP [J].</p>"
                 "<div class='scroll'>" + _html_table(rep.hops, _HOP_COLS, _HOP_HEAD)
                 + "</div></body></html>")
    p = out / "index.html"
    p.write_text("\n".join(parts))
    return p
