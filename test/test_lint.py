"""Lint and architecture: ruff and the import-linter contracts pass, and each can fail.

The contracts live in ``.importlinter`` (layers bottom to top: model, physics |
hopper_control, run, analysis, ros, app; no rclpy below ros; hopper_control sees
only the model layer); ruff's rule set in ``ruff.toml``.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PACKAGES = ("hopper_sim", "hopper_control")


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=300)


def test_ruff_passes() -> None:
    res = _run([str(BIN / "ruff"), "check", "."], ROOT)
    assert res.returncode == 0, res.stdout + res.stderr


def test_ruff_fails_on_a_violation(tmp_path: Path) -> None:
    shutil.copy(ROOT / "ruff.toml", tmp_path)
    (tmp_path / "bad.py").write_text("import os\n")        # F401: unused import
    res = _run([str(BIN / "ruff"), "check", "."], tmp_path)
    assert res.returncode == 1 and "F401" in res.stdout


def test_import_contracts_kept() -> None:
    res = _run([str(BIN / "lint-imports"), "--config", ".importlinter"], ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "0 broken" in res.stdout


def _tree_with(tmp_path: Path, module: str, line: str) -> Path:
    """A copy of the packages with ``line`` appended to ``module``'s file."""
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg,
                        ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / ".importlinter", tmp_path)
    path = tmp_path / (module.replace(".", "/") + ".py")
    path.write_text(path.read_text() + "\n" + line + "\n")
    return tmp_path


@pytest.mark.parametrize("module, line, contract", [
    ("hopper_sim.model.params", "import hopper_sim.physics.sim", "Layers"),
    ("hopper_sim.run.runner", "import hopper_sim.ros.spin", "Layers"),
    ("hopper_sim.physics.sim", "import hopper_control.controller", "Layers"),
    ("hopper_sim.analysis.load", "import rclpy", "No ROS client library"),
    ("hopper_control.controller", "import hopper_sim.run.runner", "hopper_control imports"),
])
def test_import_contracts_catch_a_violation(tmp_path, module, line, contract) -> None:
    tree = _tree_with(tmp_path, module, line)
    res = subprocess.run([str(BIN / "lint-imports"), "--config", ".importlinter"], cwd=tree,
                         capture_output=True, text=True, timeout=300,
                         env={"PYTHONPATH": str(tree), "PATH": str(BIN)})
    assert res.returncode == 1, res.stdout
    broken = [ln for ln in res.stdout.splitlines() if ln.endswith("BROKEN")]
    assert any(ln.startswith(contract) for ln in broken), res.stdout


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    adj = {m: graph.find_modules_directly_imported_by(m) for m in graph.modules}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in adj[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for m in sorted(adj):
        if m not in index:
            visit(m)
    return out


def test_no_import_cycle_between_files() -> None:
    """Function-level imports count too: a cycle is a cycle however late it closes."""
    assert _cycles(grimp.build_graph(*PACKAGES)) == []


def test_cycle_finder_finds_a_cycle(tmp_path: Path) -> None:
    # energy imports params; params importing energy closes a two-file cycle.  A fresh
    # interpreter, so that grimp finds the copy and not the packages imported here.
    tree = _tree_with(tmp_path, "hopper_sim.model.params", "import hopper_sim.model.energy")
    code = ("import sys, grimp, test_lint as t; "
            "print(t._cycles(grimp.build_graph(*t.PACKAGES, cache_dir=None)))")
    res = subprocess.run([sys.executable, "-c", code], cwd=tree, capture_output=True, text=True,
                         timeout=300, env={"PYTHONPATH": f"{tree}:{ROOT / 'test'}"})
    assert res.returncode == 0, res.stderr
    assert "['hopper_sim.model.energy', 'hopper_sim.model.params']" in res.stdout
