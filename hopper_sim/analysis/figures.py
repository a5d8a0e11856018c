"""The paper's figures (Raibert & Brown 1984, Figs. 2-13) from arrays, in its plain style.

Each ``plot_*`` function takes arrays and a matplotlib ``Axes`` (or a ``Figure``
for the multi-panel ones), draws, and returns what it drew on, so a caller (or
a test) can read the lines back.  Nothing here reads a bag; :func:`make_figures`
is the driver that takes a :class:`~hopper_sim.run.rundata.Run`, picks the
windows the paper used and writes PNG (and SVG) files.

=========================  ===========================================================
figure                      function (name for ``hopper analyze --figures``)
=========================  ===========================================================
Figs. 2, 5                  :func:`plot_vertical` -- hip, foot, actuator vs t ("vertical")
Fig. 3                      :func:`plot_phase` -- y2 vs y2', four events ("phase")
Fig. 4                      :func:`plot_energy` -- vertical energy over two hops ("energy")
Figs. 6, 7, 10, 11, 13      :func:`plot_horizontal` -- x2, x2' (+ setpoint), theta2,
                            theta1 vs t ("horizontal")
Fig. 12                     :func:`plot_cartoon` -- hip/foot dots, stick figures ("cartoon")
(animation)                 :func:`animate` -- stick figure, ground, CG print, phase
=========================  ===========================================================

matplotlib is used through ``matplotlib.figure.Figure`` with the Agg canvas
(no pyplot, no display, no global state).
"""
from __future__ import annotations

import shutil
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from hopper_sim.model.params import ModelParams
    from hopper_sim.run.rundata import Run

FloatArray = npt.NDArray[np.float64]

#: paper-like look: black thin lines, serif text, inward ticks
STYLE: dict[str, Any] = {
    "font.family": "serif",
    "font.serif": ["DejaVu Serif"],
    "font.size": 9,
    "axes.labelsize": 9,
    "axes.titlesize": 10,
    "axes.linewidth": 0.8,
    "axes.prop_cycle": __import__("cycler").cycler(color=["black"]),
    "lines.linewidth": 0.9,
    "xtick.direction": "in",
    "ytick.direction": "in",
    "xtick.top": True,
    "ytick.right": True,
    "legend.frameon": False,
    "legend.fontsize": 8,
    "savefig.dpi": 150,
    "figure.dpi": 100,
    "svg.fonttype": "none",
}
SETPOINT_STYLE = dict(color="black", linestyle=(0, (1, 1.5)), linewidth=1.1)   # "stippled"
EVENT_STYLE = dict(color="0.35", linestyle=":", linewidth=0.8)

#: figure names understood by make_figures / ``hopper analyze --figures``
FIGURES = ("vertical", "phase", "energy", "horizontal", "cartoon")
ALIASES = {"fig2": "vertical", "fig5": "vertical", "fig3": "phase", "fig4": "energy",
           "fig6": "horizontal", "fig7": "horizontal", "fig10": "horizontal",
           "fig11": "horizontal", "fig13": "horizontal", "fig12": "cartoon"}
EVENT_LABELS = {"touchdown": "TOUCHDOWN", "bottom": "BOTTOM", "liftoff": "LIFT-OFF",
                "top": "TOP"}
_EVENT_MARKERS = {"touchdown": "v", "bottom": "s", "liftoff": "^", "top": "o"}


@contextmanager
def paper_style() -> Iterator[None]:
    """rc settings of every figure here."""
    import matplotlib

    with matplotlib.rc_context(STYLE):
        yield


def new_figure(width: float, height: float, layout: str | None = "constrained") -> Figure:
    """A Figure on the Agg canvas, independent of pyplot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _stack(fig: Figure | Sequence[Axes], n: int,
           ratios: Sequence[float] | None = None) -> list[Axes]:
    """n stacked panels on one time axis, or the given ones (to overlay another run)."""
    if not hasattr(fig, "subplots"):
        axes = list(fig)  # type: ignore[arg-type]
        if len(axes) != n:
            raise ValueError(f"expected {n} axes, got {len(axes)}")
        return axes
    axes = fig.subplots(n, 1, sharex=True, gridspec_kw=dict(height_ratios=ratios))
    return list(np.atleast_1d(axes))


def _legend_above(ax: Axes) -> None:
    """A one-line legend just above the panel's right end, clear of the data."""
    ax.legend(loc="lower right", bbox_to_anchor=(1.0, 0.98), ncol=2, borderaxespad=0.0,
              handlelength=2.5, fontsize=7.5)


def _finish_stack(axes: Sequence[Axes], xlabel: str = "time [s]") -> None:
    for ax in axes:
        ax.margins(x=0)
        ax.label_outer()
    axes[-1].set_xlabel(xlabel)
    axes[0].figure.align_ylabels(list(axes))


# ----------------------------------------------------------------- Figs. 2 and 5
def plot_vertical(fig: Figure | Sequence[Axes], t: FloatArray, hip_y: FloatArray,
                  foot_y: FloatArray, chi: FloatArray, height_setpoint: FloatArray | None = None,
                  title: str | None = None, label: str | None = None,
                  line: Mapping[str, Any] | None = None) -> list[Axes]:
    """Figs. 2 and 5: hip elevation, foot elevation, actuator length vs time.

    Three panels on one time axis ("note different vertical scales").  A desired
    foot height (``height_setpoint``, on ``t``) is drawn stippled on the foot panel.
    ``fig`` may be the axes of an earlier call, to overlay a run (``line``: its
    style, ``label``: its name).  Returns the axes [hip, foot, actuator]; the data
    line of each is ``ax.lines[0]`` on a fresh figure.
    """
    ax_hip, ax_foot, ax_chi = _stack(fig, 3, (3, 2, 1.3))
    line = dict(line or {})
    ax_hip.plot(t, hip_y, label=label or "hip", **line)
    ax_hip.set_ylabel("hip elevation\n$y$ [m]")
    ax_foot.plot(t, foot_y, label=label or "foot", **line)
    if height_setpoint is not None:
        ax_foot.plot(t, height_setpoint, label="desired height $H$ (stippled)",
                     **SETPOINT_STYLE)
        if label is None:
            _legend_above(ax_foot)
    ax_foot.axhline(0.0, color="0.6", linewidth=0.6, zorder=0)
    ax_foot.set_ylabel("foot elevation\n$y_0$ [m]")
    ax_chi.plot(t, chi, label=label or "actuator", **line)
    ax_chi.set_ylabel("actuator\n$\\chi$ [m]")
    _finish_stack([ax_hip, ax_foot, ax_chi])
    if title:
        ax_hip.figure.suptitle(title, fontsize=10)
    return [ax_hip, ax_foot, ax_chi]


# ------------------------------------------------------------------------ Fig. 3
def plot_phase(ax: Axes, y2: FloatArray, dy2: FloatArray,
               events: Mapping[str, Iterable[int]] | None = None,
               y_contact: float | None = None, title: str | None = None) -> Axes:
    """Fig. 3: body altitude y2 (ordinate) against its velocity y2' (abscissa).

    ``events`` maps touchdown/bottom/liftoff/top to indices into the arrays; each
    is marked (TOUCHDOWN/LIFT-OFF where the curve crosses the touchdown height
    ``y_contact``, TOP/BOTTOM where it crosses y2' = 0) and labelled once.  The
    motion runs counterclockwise.  The trajectory is ``ax.lines[0]``.
    """
    ax.plot(dy2, y2, label="trajectory")
    ax.axvline(0.0, color="black", linewidth=0.6, zorder=0)
    if y_contact is not None:
        ax.axhline(y_contact, color="black", linewidth=0.6, zorder=0)
    offsets = {"touchdown": (8, -13), "liftoff": (-8, -18), "top": (7, 6), "bottom": (7, -13)}
    for name, idx in (events or {}).items():
        idx = np.asarray(list(idx), dtype=np.int64)
        if not idx.size:
            continue
        ax.plot(dy2[idx], y2[idx], linestyle="none", marker=_EVENT_MARKERS[name],
                markersize=5, markerfacecolor="white", markeredgecolor="black",
                label=EVENT_LABELS[name])
        dx, dy = offsets[name]
        ax.annotate(EVENT_LABELS[name], (dy2[idx[0]], y2[idx[0]]), xytext=(dx, dy),
                    textcoords="offset points", fontsize=8, ha="right" if dx < 0 else "left",
                    bbox=dict(boxstyle="square,pad=0.1", facecolor="white", edgecolor="none"))
    ax.margins(x=0.12, y=0.06)
    ax.set_xlabel("body vertical velocity $\\dot y_2$ [m/s]")
    ax.set_ylabel("body altitude $y_2$ [m]")
    if title:
        ax.set_title(title)
    return ax


# ------------------------------------------------------------------------ Fig. 4
def plot_energy(ax: Axes, t: FloatArray, total: FloatArray, kinetic: FloatArray,
                gravitational: FloatArray, elastic: FloatArray,
                t_touchdown: Iterable[float] = (), t_liftoff: Iterable[float] = (),
                title: str | None = None) -> Axes:
    """Fig. 4: vertical energy -- total, kinetic, gravitational and elastic potential [J].

    TOUCHDOWN and LIFT-OFF are vertical dotted lines.  Lines in order: total,
    kinetic, gravitational, elastic (``ax.lines[0:4]``).
    """
    ax.plot(t, total, label="total", linewidth=1.6)
    ax.plot(t, kinetic, label="kinetic", linestyle="--")
    ax.plot(t, gravitational, label="gravitational potential", linestyle="-.")
    ax.plot(t, elastic, label="elastic potential", linestyle=(0, (5, 1.5, 1, 1.5, 1, 1.5)))
    for ts, label in ((t_touchdown, "TOUCHDOWN"), (t_liftoff, "LIFT-OFF")):
        for x in ts:
            ax.axvline(x, **EVENT_STYLE)
            ax.text(x, 1.01, label, fontsize=6.5, ha="center", va="bottom", color="0.3",
                    transform=ax.get_xaxis_transform())
    ax.set_xlabel("time [s]")
    ax.set_ylabel("vertical energy [J]")
    ax.margins(x=0)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=4, handlelength=3.0)
    if title:
        ax.set_title(title, pad=14)
    return ax


# ------------------------------------------------- Figs. 6, 7, 10, 11 and 13
def plot_horizontal(fig: Figure | Sequence[Axes], t: FloatArray, x2: FloatArray,
                    dx2: FloatArray, theta2: FloatArray, theta1: FloatArray,
                    speed_setpoint: FloatArray | None = None,
                    position_setpoint: FloatArray | None = None,
                    title: str | None = None, label: str | None = None,
                    line: Mapping[str, Any] | None = None) -> list[Axes]:
    """Figs. 6, 7, 10, 11, 13: body position, forward speed, body angle, leg angle vs t.

    The desired speed (and position, Fig. 7) is drawn stippled over the measured
    one, as the paper's "shown stippled in second plot".  ``fig`` may be the axes
    of an earlier call, to overlay a run (``line``: its style, ``label``: its
    name).  Returns the axes [position, speed, body angle, leg angle]; the measured
    line of each is ``ax.lines[0]`` on a fresh figure.
    """
    ax_x, ax_v, ax_b, ax_l = _stack(fig, 4)
    line = dict(line or {})
    ax_x.plot(t, x2, label=label or "$x_2$", **line)
    if position_setpoint is not None:
        ax_x.plot(t, position_setpoint, label="desired $x_{2,d}$ (stippled)", **SETPOINT_STYLE)
        if label is None:
            _legend_above(ax_x)
    ax_x.set_ylabel("position\n$x_2$ [m]")
    ax_v.plot(t, dx2, label=label or "$\\dot x_2$", **line)
    if speed_setpoint is not None:
        ax_v.plot(t, speed_setpoint, label="desired $\\dot x_{2,d}$ (stippled)",
                  **SETPOINT_STYLE)
        if label is None:
            _legend_above(ax_v)
    ax_v.set_ylabel("forward speed\n$\\dot x_2$ [m/s]")
    ax_b.plot(t, theta2, label=label or "$\\theta_2$", **line)
    ax_b.axhline(0.0, color="0.6", linewidth=0.6, zorder=0)
    ax_b.set_ylabel("body angle\n$\\theta_2$ [rad]")
    ax_l.plot(t, theta1, label=label or "$\\theta_1$", **line)
    ax_l.axhline(0.0, color="0.6", linewidth=0.6, zorder=0)
    ax_l.set_ylabel("leg angle\n$\\theta_1$ [rad]")
    _finish_stack([ax_x, ax_v, ax_b, ax_l])
    if title:
        ax_x.figure.suptitle(title, fontsize=10)
    return [ax_x, ax_v, ax_b, ax_l]


# ----------------------------------------------------------------------- Fig. 12
def stick(foot_x: float, foot_y: float, hip_x: float, hip_y: float, cg_x: float, cg_y: float,
          theta2: float, body_len: float = 0.8, leg_top: float = 0.25
          ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Stick-figure segments: leg (foot -> hip and a stub past it) and body.

    The body is drawn as a bar of ``body_len`` through its CG, perpendicular to the
    hip-CG line (pitched by theta2), joined to the hip.  Returns (leg_x, leg_y,
    body_x, body_y) polylines.
    """
    lx, ly = hip_x - foot_x, hip_y - foot_y
    ln = max(float(np.hypot(lx, ly)), 1e-9)
    leg_x = np.array([foot_x, hip_x + leg_top * lx / ln])
    leg_y = np.array([foot_y, hip_y + leg_top * ly / ln])
    c, s = np.cos(theta2), np.sin(theta2)
    half = 0.5 * body_len
    body_x = np.array([hip_x, cg_x, cg_x - half * c, cg_x + half * c])
    body_y = np.array([hip_y, cg_y, cg_y + half * s, cg_y - half * s])
    return leg_x, leg_y, body_x, body_y


def plot_cartoon(ax: Axes, t: FloatArray, hip_x: FloatArray, hip_y: FloatArray,
                 foot_x: FloatArray, foot_y: FloatArray, x2: FloatArray, y2: FloatArray,
                 theta2: FloatArray, dot_dt: float = 0.02, stick_dt: float = 0.6,
                 title: str | None = None) -> Axes:
    """Fig. 12: hip and foot paths as dots every ``dot_dt`` s, stick figures every ``stick_dt`` s.

    ``ax.lines[0]`` / ``[1]`` are the hip / foot dots; the stick figures follow.
    Equal scales on both axes; the ground is y = 0.
    """
    t = np.asarray(t)
    dots = _every(t, dot_dt)
    sticks = _every(t, stick_dt)
    ax.plot(hip_x[dots], hip_y[dots], linestyle="none", marker=".", markersize=1.6,
            label=f"hip ({dot_dt * 1e3:g} ms/dot)")
    ax.plot(foot_x[dots], foot_y[dots], linestyle="none", marker=".", markersize=1.6,
            label="foot")
    for i in sticks:
        lx, ly, bx, by = stick(foot_x[i], foot_y[i], hip_x[i], hip_y[i], x2[i], y2[i], theta2[i])
        ax.plot(lx, ly, linewidth=1.0)
        ax.plot(bx, by, linewidth=1.6, solid_capstyle="round")
    lo = float(min(np.min(foot_x), np.min(hip_x))) - 0.6
    hi = float(max(np.max(foot_x), np.max(hip_x))) + 0.6
    ax.axhline(0.0, color="black", linewidth=1.0)
    ax.set_xlim(lo, hi)
    ax.set_ylim(-0.1, max(float(np.max(y2)) + 0.35, 1.0))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title)
    return ax


def _every(t: FloatArray, dt: float) -> npt.NDArray[np.int64]:
    """Indices of the first samples at or after t[0], t[0] + dt, t[0] + 2 dt, ...

    (robust to float noise in t: a sample within 1e-6 dt before a grid time counts)
    """
    if not len(t):
        return np.zeros(0, np.int64)
    k = np.floor((np.asarray(t) - t[0]) / dt + 1e-6)
    return np.concatenate([[0], np.flatnonzero(np.diff(k) > 0) + 1]).astype(np.int64)


# ---------------------------------------------------------------------- animation
def animate(run: Run, path: str | Path, model: ModelParams | None = None,
            t0: float | None = None, t1: float | None = None, fps: float = 20.0,
            speed: float = 1.0, view: float | None = None, dpi: int = 80,
            progress: Callable[[int, int], None] | None = None) -> list[Path]:
    """GIF (and MP4 when ffmpeg is installed) of the stick figure over [t0, t1].

    Shows the ground, the hip path so far, the CG print (locus of the projection
    of the system's CG during stance, as in Fig. 9) of the current or last
    stance, the time and the phase (controller phase when recorded, else
    stance/flight).  ``speed`` > 1 plays faster than real time; the camera follows
    the hip with a ``view`` m wide window (default: what fits the height at equal
    scales).  Returns the files.
    """
    from contextlib import ExitStack

    from matplotlib.animation import FFMpegWriter, PillowWriter

    from hopper_sim.model.conventions import ControllerPhase
    from hopper_sim.model.params import ModelParams

    m = model or ModelParams()
    sl = run.window(t0, t1)
    t = run.t[sl]
    frames = _every(t, speed / fps) + sl.start
    hx, hy = run.hip_x, run.hip_y
    cgx, _ = run.system_cg(m)
    td = run.events.touchdown
    lo = run.events.liftoff
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with paper_style():
        fig = new_figure(7.0, 3.4, layout=None)
        ax = fig.add_subplot(1, 1, 1)
        ax.axhline(0.0, color="black", linewidth=1.2)
        trail, = ax.plot([], [], linestyle="none", marker=".", markersize=1.5, color="0.5")
        leg, = ax.plot([], [], linewidth=1.6)
        body, = ax.plot([], [], linewidth=2.4, solid_capstyle="round")
        cgp, = ax.plot([], [], linewidth=4.0, color="0.45", solid_capstyle="butt")
        text = ax.text(0.01, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)
        ax.set_aspect("equal")
        y_lo, y_hi = -0.15, max(float(np.max(run.y2[sl])) + 0.4, 1.6)
        ax.set_ylim(y_lo, y_hi)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        box = dict(left=0.08, right=0.98, bottom=0.15, top=0.95)
        fig.subplots_adjust(**box)
        if view is None:
            w_in = (box["right"] - box["left"]) * fig.get_figwidth()
            h_in = (box["top"] - box["bottom"]) * fig.get_figheight()
            view = (y_hi - y_lo) * w_in / h_in

        def draw(k: int) -> tuple:
            i = int(frames[k])
            lx, ly, bx, by = stick(run.x0[i], run.y0[i], hx[i], hy[i], run.x2[i], run.y2[i],
                                   run.theta2[i])
            leg.set_data(lx, ly)
            body.set_data(bx, by)
            past = frames[: k + 1]
            trail.set_data(hx[past], hy[past])
            j = np.searchsorted(td, i, "right") - 1
            if j >= 0:
                start = td[j]
                ends = lo[lo > start]
                end = min(int(ends[0]) - 1, i) if ends.size else i
                cgp.set_data([cgx[start], cgx[end]], [0.0, 0.0])
            if run.phase is not None:
                try:
                    ph = ControllerPhase(int(run.phase[i])).name.replace("_", " ").lower()
                except ValueError:
                    ph = str(int(run.phase[i]))
            else:
                ph = "stance" if run.contact[i] else "flight"
            text.set_text(f"t = {run.t[i]:6.2f} s   {ph}   $\\dot x_2$ = {run.dx2[i]:+.2f} m/s")
            ax.set_xlim(hx[i] - view / 2, hx[i] + view / 2)
            if progress:
                progress(k + 1, len(frames))
            return leg, body, trail, cgp, text

        # one render per frame: the writers grab what draw() set up (FuncAnimation would
        # render each frame two or three times)
        written = [out.with_suffix(".gif")]
        writers = [PillowWriter(fps=fps)]
        if shutil.which("ffmpeg") and FFMpegWriter.isAvailable():
            written.append(out.with_suffix(".mp4"))
            writers.append(FFMpegWriter(fps=fps))
        with ExitStack() as stack:
            for wr, p in zip(writers, written):
                stack.enter_context(wr.saving(fig, p, dpi))
            for k in range(len(frames)):
                draw(k)
                for wr in writers:
                    wr.grab_frame()
    return written


# ------------------------------------------------------------------------ driver
def resolve_names(spec: str | Iterable[str] | None, run: Run | None = None) -> list[str]:
    """Figure names from ``"all"``, ``"fig2,fig3"`` or ``["vertical", ...]`` (in FIGURES order).

    ``all`` means every figure that suits the run: the horizontal plots and the
    cartoon only when it moves horizontally (a setpoint of speed or position is
    non-zero, or the body travels / tilts noticeably).
    """
    if spec is None or spec == "all":
        names = list(FIGURES)
        if run is not None and not _moves(run):
            names = [n for n in names if n not in ("horizontal", "cartoon")]
        return names
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out = set()
    for item in (i.strip().lower() for i in items if i.strip()):
        name = ALIASES.get(item, item)
        if name not in FIGURES:
            raise ValueError(f"unknown figure {item!r}; known: all, "
                             f"{', '.join(FIGURES)}, {', '.join(sorted(ALIASES))}")
        out.add(name)
    return [n for n in FIGURES if n in out]


def _moves(run: Run) -> bool:
    sp = any(k in ("speed", "position") and v != 0.0 for _, k, v in run.setpoints)
    return bool(sp or np.ptp(run.x2) > 0.3 or np.max(np.abs(run.theta2)) > 0.05)


def figure_for(run: Run, name: str, model: ModelParams | None = None,
               label: str | None = None) -> Figure:
    """One named figure (see FIGURES) of the run, drawn in the paper's style, not saved.

    The windows are the paper's: Fig. 3 the last 2 s, Fig. 4 the last two
    strides from TOP to TOP, everything else the whole run.
    """
    from hopper_sim.analysis.derived import energy_series, energy_window, load_model, phase_window

    name = ALIASES.get(name, name)
    label = label or run.name
    with paper_style():
        if name == "vertical":
            fig = new_figure(7.0, 5.6)
            plot_vertical(fig, run.t, run.hip_y, run.y0, run.chi, run.setpoint_series("height"),
                          title=f"{label}: vertical hopping (Figs. 2, 5)")
        elif name == "phase":
            sl = phase_window(run)
            fig = new_figure(5.2, 5.2)
            ax = fig.add_subplot(1, 1, 1)
            ev = {n: getattr(run.events, n) for n in EVENT_LABELS}
            ev = {n: i[(i >= sl.start) & (i < sl.stop)] - sl.start for n, i in ev.items()}
            td = run.events.touchdown
            td = td[(td >= sl.start) & (td < sl.stop)]
            y_c = float(np.mean(run.y2[td])) if td.size else None
            plot_phase(ax, run.y2[sl], run.dy2[sl], ev, y_c,
                       title=f"{label}: phase plot, t = {run.t[sl][0]:.2f} .. "
                             f"{run.t[sl][-1]:.2f} s (Fig. 3)")
        elif name == "energy":
            es = energy_series(run, model or load_model(), energy_window(run))
            t0, t1 = es.t[0], es.t[-1]
            pick = lambda a: a[(a >= t0) & (a <= t1)]
            fig = new_figure(7.0, 4.2)
            ax = fig.add_subplot(1, 1, 1)
            plot_energy(ax, es.t, es.total, es.kinetic, es.gravitational, es.elastic,
                        pick(run.events.times("touchdown")), pick(run.events.times("liftoff")),
                        title=f"{label}: vertical energy, two hops (Fig. 4)")
        elif name == "horizontal":
            fig = new_figure(7.0, 7.0)
            # with position control (eq. 23) the speed setpoint is the controller's own,
            # not recorded: then the desired position is drawn instead
            has_pos = sum(k == "position" for _, k, _ in run.setpoints) > 1
            has_speed = sum(k == "speed" for _, k, _ in run.setpoints) > 1 or not has_pos
            plot_horizontal(fig, run.t, run.x2, run.dx2, run.theta2, run.theta1,
                            run.setpoint_series("speed") if has_speed else None,
                            run.setpoint_series("position") if has_pos else None,
                            title=f"{label}: horizontal control (Figs. 6, 7, 10, 11, 13)")
        elif name == "cartoon":
            span = float(np.ptp(np.concatenate([run.hip_x, run.x0]))) + 1.2
            width = min(max(7.0, 0.75 * span + 1.5), 24.0)
            y_span = max(float(np.max(run.y2)) + 0.35, 1.0) + 0.1
            fig = new_figure(width, min(max((width - 0.9) * y_span / span + 1.0, 2.2), 8.0))
            ax = fig.add_subplot(1, 1, 1)
            plot_cartoon(ax, run.t, run.hip_x, run.hip_y, run.x0, run.y0, run.x2, run.y2,
                         run.theta2, title=f"{label}: running cartoon, 20 ms/dot, "
                                           "0.6 s/stick figure (Fig. 12)")
        else:
            raise ValueError(f"unknown figure {name!r}; known: {', '.join(FIGURES)}")
    return fig


def make_figures(run: Run, out_dir: str | Path, names: Iterable[str] | None = None,
                 model: ModelParams | None = None, svg: bool = False,
                 label: str | None = None,
                 progress: Callable[[str], None] | None = None) -> dict[str, list[Path]]:
    """Draw the named figures (default: all that suit the run) into ``out_dir``.

    Writes ``<name>.png`` (and ``<name>.svg``); returns name -> files.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = resolve_names(None, run) if names is None else list(names)
    files: dict[str, list[Path]] = {}
    for name in names:
        if progress:
            progress(f"figure {name}")
        fig = figure_for(run, name, model, label)
        paths = [out / f"{name}.png"] + ([out / f"{name}.svg"] if svg else [])
        with paper_style():
            for p in paths:
                fig.savefig(p)
        files[name] = paths
    return files
