"""``hopper stability``: fixed point and multipliers of a scenario's final gait.

    hopper stability SCENARIO [--set KEY=VALUE ...] [--json OUT] [--plot OUT.png]

``--set`` changes the scenario, then applies again on top of its final setpoints
(so ``--set control.speed=1.0`` studies the 1 m/s gait of a scenario that ends at
rest).  See :mod:`hopper_sim.run.stability` for the coordinates and the method.
Exit status 0 for a stable gait, 1 for an unstable one, 2 for no gait (a fall,
a bad scenario).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hopper_sim.app import errors
from hopper_sim.app.args import parse_sets
from hopper_sim.app.errors import UsageError


def _check_outputs(args: argparse.Namespace) -> None:
    """The options' files and marks, before any gait is computed."""
    if args.json:
        errors.output_file(args.json, "--json")
    if args.plot:
        errors.output_file(args.plot, "--plot")
    for mark in args.mark or []:
        if not args.sweep or not args.plot:
            raise UsageError(f"--mark {mark} marks a value on the --sweep plot",
                             "add --sweep KEY=START:STOP:COUNT and --plot OUT.png")
        label, sep, val = mark.partition("=")
        try:
            ok = bool(sep and label.strip()) and float(val) == float(val)
        except ValueError:
            ok = False
        if not ok:
            raise UsageError(f"--mark {mark}: expected LABEL=VALUE", "e.g. --mark printed=0.05")


def cmd_stability(args: argparse.Namespace) -> int:
    from hopper_sim.run.scenario import load
    from hopper_sim.run.stability import StabilityError, analyse
    sets = parse_sets(args.set)
    _check_outputs(args)
    if args.sweep:
        return cmd_sweep(args, sets)
    sc = load(args.scenario, sets)
    try:
        res = analyse(sc, sets)
    except StabilityError as exc:       # no gait to study: a result, said in one line
        print(f"hopper stability: {exc}", file=sys.stderr)
        return 2
    out = res.to_json()
    print(format_report(out))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    if args.plot:
        plot_multipliers([(sc.name, res.multipliers)], args.plot,
                         f"{sc.name}: spectral radius {res.spectral_radius:.3f}")
    return 0 if res.stable else 1


#: the most points a sweep may ask for (each is a fixed point search, ~1 s)
MAX_SWEEP_POINTS = 1000


def parse_sweep(text: str) -> tuple[str, list[float]]:
    from hopper_sim.model import yamlio
    from hopper_sim.model.params import unknown_name
    from hopper_sim.run.scenario import parameter_names
    key, sep, rng = text.partition("=")
    key = key.strip()
    parts = rng.split(":")
    fix = "e.g. --sweep control.K1=0.1:0.4:7"
    if not sep or not key or len(parts) != 3:
        raise UsageError(f"--sweep {text}: expected KEY=START:STOP:COUNT", fix)
    if key not in parameter_names():
        raise UsageError(f"--sweep: {unknown_name('parameter', key, parameter_names())}")
    try:
        a, b, n = (yamlio.load(p, "--sweep") for p in parts)
    except yamlio.YAMLSyntaxError:
        a = b = n = None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v == v
               for v in (a, b)):
        raise UsageError(f"--sweep {text}: START and STOP must be numbers", fix)
    if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= MAX_SWEEP_POINTS:
        raise UsageError(f"--sweep {text}: COUNT must be a whole number in [2, "
                         f"{MAX_SWEEP_POINTS}]", fix)
    return key, [a + (b - a) * i / (n - 1) for i in range(n)]


def cmd_sweep(args: argparse.Namespace, sets: dict) -> int:
    from hopper_sim.run.scenario import load
    from hopper_sim.run.stability import StabilityError, crossing, sweep
    key, values = parse_sweep(args.sweep)
    sc = load(args.scenario, sets)
    try:
        names, points = sweep(sc, key, values, sets)
    except StabilityError as exc:
        print(f"hopper stability: {exc}", file=sys.stderr)
        return 2
    print(f"{sc.name}: spectral radius of the final gait against {key}")
    print(f"{key:>14s}  radius   residual  dominant multiplier")
    for p in points:
        m = p.multipliers[int(abs(p.multipliers).argmax())]
        print(f"{p.value:14.4f}  {p.spectral_radius:.4f}  {p.residual:.1e}  "
              f"{m.real:+.4f}{m.imag:+.4f}j")
    xs = crossing(points)
    print("crosses 1 at " + (", ".join(f"{key} = {x:.4f}" for x in xs) if xs else "no value"))
    if args.json:
        Path(args.json).write_text(json.dumps({
            "scenario": sc.name, "key": key, "overrides": sets, "coordinates": names,
            "crossings": xs,
            "points": [{"value": p.value, "spectral_radius": p.spectral_radius,
                        "residual": p.residual,
                        "multipliers": [[float(x.real), float(x.imag)] for x in p.multipliers]}
                       for p in points]}, indent=1) + "\n")
    if args.plot:
        from hopper_sim.run.stability import final_setup
        ctl = final_setup(sc, sets)[1]
        gains = ", ".join(f"{k} = {getattr(ctl, k):g}" for k in ("K1", "K2", "K3")
                          if f"control.{k}" != key)
        plot_sweep(f"{sc.name} (method {ctl.method}, {gains})", key, points, xs, args.plot,
                   marks=args.mark)
    return 0


def plot_sweep(name: str, key: str, points: list, xs: list[float], path: str,
               marks: list[str] | None = None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot([p.value for p in points], [p.spectral_radius for p in points], "o-", ms=3,
            label="spectral radius of the return map")
    ax.axhline(1.0, color="k", lw=0.8)
    stable = [p.value for p in points if p.spectral_radius < 1.0]
    if stable:
        lo = max([x for x in xs if x <= min(stable)], default=min(stable))
        hi = min([x for x in xs if x >= max(stable)], default=max(stable))
        ax.axvspan(lo, hi, color="g", alpha=0.12, label="stable")
    for x in xs:
        ax.axvline(x, color="g", ls=":", lw=1.0)
        ax.annotate(f"{x:.3f}", (x, 1.0), textcoords="offset points", xytext=(3, -12),
                    fontsize=8, color="g")
    for mark in marks or []:
        label, _, val = mark.partition("=")
        ax.axvline(float(val), color="r", ls="--", lw=0.8)
        ax.annotate(label, (float(val), ax.get_ylim()[1]), textcoords="offset points",
                    xytext=(3, -12), fontsize=8, color="r")
    ax.set_xlabel(key)
    ax.set_ylabel("max |multiplier| per hop")
    ax.set_title(f"{name}: final gait", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def format_report(out: dict) -> str:
    lines = [f"{out['setup']['scenario']}: method {out['setup']['method']}, speed "
             f"{out['setup']['speed']:g} m/s, tick {out['setup']['rate_hz']:g} Hz",
             "fixed point at TOP (residual {:.1e}):".format(out["residual"])]
    lines += [f"  {k:9s} {v:+.5f}" for k, v in out["fixed_point"].items()]
    lines.append("multipliers (|.|):")
    lines += [f"  {re:+.4f} {im:+.4f}j  ({abs(complex(re, im)):.4f})"
              for re, im in out["multipliers"]]
    dom = out["dominant_mode"]
    lines.append(f"spectral radius {out['spectral_radius']:.4f} per hop "
                 f"({'stable' if out['stable'] else 'UNSTABLE'}; 1 % in "
                 f"{out['hops_to_1_percent']:.1f} hops); dominant mode "
                 f"{'real' if dom['real'] else 'complex'}, mostly {', '.join(dom['largest'])}")
    lines.append("step-size study (h: spectral radius; largest three multipliers):")
    for h, st in out["step_study"].items():
        m = ", ".join(f"{re:+.3f}{im:+.3f}j" for re, im in st["multipliers"][:3])
        lines.append(f"  {h:>6s}: {st['spectral_radius']:.4f}; {m}")
    return "\n".join(lines)


def plot_multipliers(sets: list, path: str, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    fig, ax = plt.subplots(figsize=(5, 5))
    a = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(a), np.sin(a), "k-", lw=0.8, label="unit circle")
    for label, m in sets:
        m = np.asarray(m)
        ax.plot(m.real, m.imag, "o", label=label)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.8", lw=0.5)
    ax.axvline(0, color="0.8", lw=0.5)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def add_subcommands(sub) -> None:
    s = sub.add_parser("stability", help="fixed point and Floquet multipliers of a "
                       "scenario's final gait (apex-to-apex return map)")
    s.add_argument("scenario", help="scenario name (fig13) or YAML file")
    s.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a parameter (also on top of the final setpoints)")
    s.add_argument("--json", help="write the result as JSON here")
    s.add_argument("--plot", help="plot the multipliers in the complex plane (PNG)")
    s.add_argument("--sweep", metavar="KEY=START:STOP:COUNT",
                   help="the spectral radius against one parameter (plot: against it)")
    s.add_argument("--mark", action="append", metavar="LABEL=VALUE",
                   help="with --sweep --plot: mark a parameter value (e.g. printed=0.05)")
    s.set_defaults(func=cmd_stability)
