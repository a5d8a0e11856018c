"""Two runs overlaid (e.g. Method 2 vs Method 3 through the same speed steps)."""
from __future__ import annotations

import html
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hopper_sim.analysis import figures as F
from hopper_sim.analysis import report as R
from hopper_sim.model.params import ModelParams
from hopper_sim.run.rundata import Run

#: run A black solid, run B grey dashed
STYLES = (dict(color="black", linewidth=0.9), dict(color="0.45", linewidth=0.9,
                                                   linestyle=(0, (4, 1.5))))


def compare(a: Run, b: Run, out_dir: str | Path, labels: tuple[str, str] | None = None,
            model: ModelParams | None = None, svg: bool = False,
            progress: Callable[[str], None] | None = None) -> dict[str, Path]:
    """Overlay figures (horizontal and vertical), metrics of both, compare.html / .json."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    la, lb = labels or (a.name, b.name)
    if la == lb:
        la, lb = f"A: {la}", f"B: {lb}"
    files: dict[str, Path] = {}
    with F.paper_style():
        for name in ("horizontal", "vertical"):
            if progress:
                progress(f"overlay {name}")
            fig = F.new_figure(7.0, 7.0 if name == "horizontal" else 5.6)
            axes = None
            for run, lab, style in ((a, la, STYLES[0]), (b, lb, STYLES[1])):
                if name == "horizontal":
                    sp = run.setpoint_series("speed") if run is a else None
                    axes = F.plot_horizontal(axes or fig, run.t, run.x2, run.dx2, run.theta2,
                                             run.theta1, sp, label=lab, line=style)
                else:
                    sp = run.setpoint_series("height") if run is a else None
                    axes = F.plot_vertical(axes or fig, run.t, run.hip_y, run.y0, run.chi, sp,
                                           label=lab, line=style)
            assert axes is not None
            handles = [ln for ln in axes[0].lines if ln.get_label() in (la, lb)]
            handles += [ln for ax in axes for ln in ax.lines
                        if ln.get_label().startswith("desired")][:1]
            fig.legend(handles, [h.get_label() for h in handles], loc="outside upper center",
                       ncol=3)
            for suffix in ((".png", ".svg") if svg else (".png",)):
                p = out / f"compare_{name}{suffix}"
                fig.savefig(p)
                files[f"{name}{suffix}"] = p
    if progress:
        progress("metrics")
    ra, rb = R.build(a, model), R.build(b, model)
    summary = {la: _plateau_summary(ra), lb: _plateau_summary(rb)}
    p = out / "compare.json"
    p.write_text(json.dumps(R._clean({"a": {"label": la, **ra.as_dict()},
                                      "b": {"label": lb, **rb.as_dict()},
                                      "summary": summary}), indent=1, allow_nan=False))
    files["json"] = p
    files["html"] = _html(out, ra, rb, la, lb, files)
    files["text"] = out / "compare.txt"
    files["text"].write_text(format_comparison(ra, rb, la, lb))
    return files


def _plateau_summary(rep: R.Report) -> dict[str, float]:
    """Run-wide figures of merit: mean |speed error|, mean RMS, max |theta2|."""
    pl = [p for p in rep.plateaus if p.hops]
    arr = lambda n: np.array([getattr(p, n) for p in pl], float)
    nanmean = lambda x: float(np.nanmean(x)) if np.isfinite(x).any() else math.nan
    th = [h.theta2_maxabs for h in rep.hops]
    return {"plateaus": len(pl),
            "speed_abs_err_mean": nanmean(np.abs(arr("speed_mean_err"))) if pl else math.nan,
            "speed_rms_err_mean": nanmean(arr("speed_rms_err")) if pl else math.nan,
            "height_abs_err_mean": nanmean(np.abs(arr("height_mean_err"))) if pl else math.nan,
            "theta2_maxabs": float(max(th)) if th else math.nan,
            "hops": len(rep.hops)}


def format_comparison(ra: R.Report, rb: R.Report, la: str, lb: str) -> str:
    sa, sb = _plateau_summary(ra), _plateau_summary(rb)
    w = max(len(la), len(lb), 8)
    lines = [f"{'':28s}{la:>{w}s}  {lb:>{w}s}"]
    for k in sa:
        fa, fb = sa[k], sb[k]
        fmt = (lambda v: f"{v:{w}.4f}" if isinstance(v, float) and math.isfinite(v)
               else f"{v!s:>{w}}")
        lines.append(f"{k:28s}{fmt(fa)}  {fmt(fb)}")
    for lab, rep in ((la, ra), (lb, rb)):
        lines += ["", f"{lab}:"] + R._table(rep.plateaus, R._PL_COLS, R._PL_HEAD)
    return "\n".join(lines)


def _html(out: Path, ra: R.Report, rb: R.Report, la: str, lb: str,
          files: dict[str, Path]) -> Path:
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>compare</title>"
             f"<style>{R._CSS}</style></head><body>"
             f"<h1>{html.escape(la)} (black) vs {html.escape(lb)} (grey, dashed)</h1>",
             f"<p>{html.escape(ra.run.summary())}</p><p>{html.escape(rb.run.summary())}</p>",
             "<pre>" + html.escape(format_comparison(ra, rb, la, lb).split("\n\n")[0])
             + "</pre><div class='figs'>"]
    for key in ("horizontal.png", "vertical.png"):
        if key in files:
            parts.append(f"<figure><img src='{files[key].name}'></figure>")
    parts.append("</div>")
    for lab, rep in ((la, ra), (lb, rb)):
        parts.append(f"<h2>{html.escape(lab)}: plateaus</h2>"
                     + R._html_table(rep.plateaus, R._PL_COLS, R._PL_HEAD))
    parts.append("</body></html>")
    p = out / "compare.html"
    p.write_text("\n".join(parts))
    return p
