"""Print the README's parameter table from the parameter dataclasses (one source of truth).

    python tools/param_table.py            # print the table
    python tools/param_table.py --check    # exit 1 if README.md's table is stale
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

BEGIN = "<!-- param-table:begin (tools/param_table.py) -->"
END = "<!-- param-table:end -->"


def table() -> str:
    from hopper_control.params import ControllerParams
    from hopper_control.safety import SafetyParams, SetpointLimits
    from hopper_sim.model.params import ActuatorParams, IntegratorParams, ModelParams, bounds_text
    from hopper_sim.ros.node_params import NODE_GROUPS, NODE_READ_ONLY

    def bounds(group, field_name):
        m = group.__dataclass_fields__[field_name].metadata
        return bounds_text(m.get("lo"), m.get("hi"), bool(m.get("lo_open")), "-",
                           m.get("choices")).replace("|", "\\|")

    rows = ["| parameter | default | unit | range | meaning |", "|---|---|---|---|---|"]
    for group in (ModelParams, ActuatorParams, IntegratorParams, ControllerParams,
                  SetpointLimits, SafetyParams):
        for (name, default, unit, doc), f in zip(group.describe(), group.__dataclass_fields__):
            rows.append(f"| `{name}` | {default!r} | {unit} | {bounds(group, f)} | {doc} |")
    for node, group in NODE_GROUPS.items():   # the nodes' own parameters
        for (name, default, unit, doc), f in zip(group.describe(), group.__dataclass_fields__):
            ro = ", read-only" if name in NODE_READ_ONLY[node] else ""
            rows.append(f"| `{name}` ({node} node{ro}) | {default!r} | {unit} | "
                        f"{bounds(group, f)} | {doc} |")
    return "\n".join(rows)


def readme_section() -> str:
    return f"{BEGIN}\n{table()}\n{END}"


def main() -> int:
    if "--check" in sys.argv:
        text = (ROOT / "README.md").read_text()
        return 0 if readme_section() in text else 1
    print(table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
