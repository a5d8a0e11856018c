"""The plots and the index page of a sweep's output directory (``hopper sweep``).

A 2-D grid gets one heat map per metric (first grid parameter up, second across,
one cell per point at its grid position, so any spacing of values shows as it was
asked), a 1-D grid one line plot per metric; points that fell, diverged or could
not run are marked, and the settled-gait metrics are blank there (no gait).
``index.html`` links the table, the spec and every plot.  matplotlib through
``Figure`` with the Agg canvas, as in :mod:`hopper_sim.analysis.figures`.
"""
from __future__ import annotations

import html
import math
from collections import Counter
from pathlib import Path

import numpy as np

from hopper_sim.run.sweep import METRIC_DOCS, SPEC_COPY, TABLE_NAME, Spec, read_columns

#: metrics that describe a settled gait: blank where the point has none
GAIT_METRICS = ("speed_error", "max_abs_theta2", "apex_height_error", "mean_speed")
#: signed errors: a diverging colour map centred on zero
SIGNED = ("speed_error", "apex_height_error")
#: past this many cells a side the per-cell markers would hide the map
MAX_MARKED_SIDE = 40
#: tick labels per axis at most, and their significant digits (a value of a
#: {start, stop, num} range is a long decimal: 0.0420420...)
MAX_TICKS = 8
TICK_DIGITS = 3


def _figure(size=(6.4, 4.8)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    return fig


def _num(s: str) -> float:
    try:
        return float(s)
    except ValueError:
        return math.nan


def _values(spec: Spec, cols: dict[str, list[str]], metric: str) -> np.ndarray:
    v = np.array([_num(s) for s in cols[metric]], dtype=float)
    if metric in GAIT_METRICS:
        v[np.array(cols["status"]) != "ok"] = np.nan
    return v


def _ticks(ax_set, values: tuple, setter_labels) -> None:
    step = max(1, math.ceil(len(values) / MAX_TICKS))
    idx = list(range(0, len(values), step))
    ax_set(idx)
    setter_labels([f"{values[i]:.{TICK_DIGITS}g}" if isinstance(values[i], (int, float))
                   else str(values[i]) for i in idx])


def _norm_cmap(metric: str, v: np.ndarray):
    from matplotlib import colormaps
    from matplotlib.colors import Normalize, TwoSlopeNorm
    finite = v[np.isfinite(v)]
    lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
    if lo == hi:
        lo, hi = lo - 0.5, hi + 0.5
    if metric in SIGNED:
        m = max(abs(lo), abs(hi))
        norm, name = Normalize(-m, m), "RdBu_r"
    elif metric == "spectral_radius" and lo < 1.0 < hi:
        norm, name = TwoSlopeNorm(1.0, lo, hi), "coolwarm"      # stable blue, unstable red
    else:
        norm, name = Normalize(lo, hi), "viridis"
    return norm, colormaps[name].with_extremes(bad="0.85")


def heat_map(spec: Spec, cols: dict[str, list[str]], metric: str, path: Path) -> None:
    a0, a1 = spec.axes
    n0, n1 = len(a0.values), len(a1.values)
    grid = np.full((n0, n1), np.nan)
    status = np.full((n0, n1), "", dtype=object)
    for k, (idx, val) in enumerate(zip(cols["index"], _values(spec, cols, metric))):
        i, j = divmod(int(idx), n1)
        grid[i, j] = val
        status[i, j] = cols["status"][k]
    fig = _figure()
    ax = fig.add_subplot()
    norm, cmap = _norm_cmap(metric, grid)
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap=cmap, norm=norm,
                   interpolation="nearest")
    fig.colorbar(im, ax=ax, label=metric)
    if max(n0, n1) <= MAX_MARKED_SIDE:
        for st, marker, colour, label in (("fell", "x", "k", "fell"),
                                          ("diverged", "+", "r", "diverged"),
                                          ("error", "s", "m", "error")):
            ii, jj = np.nonzero(status == st)
            if len(ii):
                ax.scatter(jj, ii, marker=marker, c=colour, s=30, label=label,
                           facecolors="none" if marker == "s" else None)
        if ax.get_legend_handles_labels()[0]:
            # above the map, beside the title: never over a cell
            ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=3, fontsize=7,
                      frameon=False, borderaxespad=0.2)
    _ticks(ax.set_xticks, a1.values, ax.set_xticklabels)
    _ticks(ax.set_yticks, a0.values, ax.set_yticklabels)
    ax.set_xlabel(a1.key)
    ax.set_ylabel(a0.key)
    ax.set_title(f"{Path(spec.job.scenario).stem}: {metric}", fontsize=10, loc="left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def line_plot(spec: Spec, cols: dict[str, list[str]], metric: str, path: Path) -> None:
    (a0,) = spec.axes
    v = _values(spec, cols, metric)
    order = np.argsort([int(i) for i in cols["index"]])
    x = np.arange(len(a0.values))
    y = np.full(len(x), np.nan)
    y[[int(cols["index"][k]) for k in order]] = v[order]
    fig = _figure((6.4, 4.0))
    ax = fig.add_subplot()
    ax.plot(x, y, "o-", ms=3)
    st = np.array(cols["status"])
    bad = [int(cols["index"][k]) for k in np.flatnonzero(st != "ok")]
    if bad:
        lo = np.nanmin(y) if np.isfinite(y).any() else 0.0
        ax.plot(bad, [lo] * len(bad), "kx", label="fell / diverged / error")
        ax.legend(fontsize=7)
    _ticks(ax.set_xticks, a0.values, ax.set_xticklabels)
    ax.set_xlabel(a0.key)
    ax.set_ylabel(metric)
    ax.set_title(f"{Path(spec.job.scenario).stem}: {metric}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def make_report(spec: Spec, out: str | Path) -> list[Path]:
    """Plots for a 1-D or 2-D grid and ``index.html``; returns the files written."""
    out = Path(out)
    table = out / TABLE_NAME
    plots = len(spec.axes) in (1, 2)
    # a grid without plots needs only the status counts (rows read one at a time)
    cols = read_columns(table, ["index", "status", *spec.metrics] if plots else ["status"])
    written: list[Path] = []
    if plots and cols["index"]:
        draw = heat_map if len(spec.axes) == 2 else line_plot
        for m in spec.metrics:
            p = out / f"{m}.png"
            draw(spec, cols, m, p)
            written.append(p)
    counts = Counter(cols["status"])
    index = out / "index.html"
    index.write_text(_index_html(spec, counts, written))
    return written + [index]


def _index_html(spec: Spec, counts: Counter, plots: list[Path]) -> str:
    esc = html.escape
    n = sum(counts.values())
    summary = ", ".join(f"{counts.get(s, 0)} {s}" for s in ("ok", "fell", "diverged", "error"))
    grid = "".join(f"<li><code>{esc(a.key)}</code>: {len(a.values)} values, "
                   f"{esc(', '.join(map(str, a.values[:8])))}"
                   f"{' ...' if len(a.values) > 8 else ''}</li>" for a in spec.axes)
    if plots:
        figs = "".join(f'<figure><a href="{p.name}"><img src="{p.name}" width="560"></a>'
                       f"<figcaption><code>{esc(p.stem)}</code>: "
                       f"{esc(METRIC_DOCS.get(p.stem, ''))}</figcaption></figure>"
                       for p in plots)
    else:
        figs = (f"<p>No plots: a {len(spec.axes)}-D grid (plots are drawn for 1-D and "
                "2-D grids); the table has every point.</p>")
    glossary = "".join(f"<tr><td><code>{esc(k)}</code></td><td>{esc(v)}</td></tr>"
                       for k, v in METRIC_DOCS.items())
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>sweep: {esc(Path(spec.path).name)}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:1em auto}}
figure{{display:inline-block;margin:0.5em}}td{{padding:0 0.6em}}</style></head><body>
<h1>Sweep of {esc(Path(spec.job.scenario).stem)}</h1>
<p>{esc(spec.description)}</p>
<p>{n} of {spec.size} points in <a href="{TABLE_NAME}">{TABLE_NAME}</a>: {esc(summary)}.
Spec: <a href="{SPEC_COPY}">{SPEC_COPY}</a>.</p>
<ul>{grid}</ul>
{figs}
<h2>Columns</h2><table>{glossary}</table>
</body></html>
"""
