"""Argument helpers shared by the ``hopper`` subcommands (run, launch)."""
from __future__ import annotations

import yaml


def parse_sets(items: list[str]) -> dict:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set expects key=value, got {item!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def analyze_after(bag: str, quiet: bool) -> int:
    """``--analyze``: the plots and metrics of the bag just written (hopper analyze)."""
    from hopper_sim.app.analyze import main as analysis_main
    return analysis_main(["analyze", str(bag)] + (["--quiet"] if quiet else []))
