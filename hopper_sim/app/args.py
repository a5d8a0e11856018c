"""Argument helpers shared by the ``hopper`` subcommands (run, launch, stability, ...)."""
from __future__ import annotations

from typing import Any

from hopper_sim.app.errors import UsageError


def parse_sets(items: list[str] | None) -> dict[str, Any]:
    """``--set KEY=VALUE`` items -> {KEY: value}; values are YAML with decimal numbers
    (hopper_sim.model.yamlio: ``1e-3`` is a number, ``0x10`` is not).  Whether KEY
    names a parameter is checked where the scenario is loaded."""
    from hopper_sim.model import yamlio
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"--set {item}: expected KEY=VALUE", "e.g. --set control.K1=0.25")
        if not value.strip():
            raise UsageError(f"--set {item}: no value for {key}", f"e.g. --set {key}=0.25")
        try:
            out[key] = yamlio.load(value, f"--set {key}")
        except yamlio.YAMLSyntaxError as exc:
            raise UsageError(f"--set {item}: not a value: {exc.problem}",
                             "quote strings, write numbers as 0.25 or 1e-3") from None
        if isinstance(out[key], (dict, list)) or out[key] is None:
            raise UsageError(f"--set {item}: {value!r} is not a single value",
                             "give a number, true/false or a name")
    return out


def analyze_after(bag: str, quiet: bool) -> int:
    """``--analyze``: the plots and metrics of the bag just written (hopper analyze)."""
    from hopper_sim.app.analyze import main as analysis_main
    return analysis_main(["analyze", str(bag)] + (["--quiet"] if quiet else []))
