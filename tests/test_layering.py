"""The numeric core imports neither yaml, matplotlib nor the CLI (DESIGN.md sec. 3)."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "launchopt"
CORE = ["mechanics.py", "flight.py", "integrators.py", "simulate.py", "trajectory.py", *sorted(
    str(p.relative_to(SRC)) for p in (SRC / "models").glob("*.py")), *sorted(
    str(p.relative_to(SRC)) for p in (SRC / "optimize").glob("*.py"))]
FORBIDDEN = {"yaml", "matplotlib", "launchopt.cli", "launchopt.problem", "launchopt.plots", "launchopt.yamlfile",
             "launchopt.designfile", "launchopt.checking", "launchopt.testing"}


def imported_modules(path: Path) -> set[str]:
    package = "launchopt" + ("".join("." + part for part in path.relative_to(SRC).parent.parts))
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")
            if node.level:
                base = base[: len(base) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


def test_core_does_not_import_io_or_plotting():
    assert len(CORE) >= 10
    for rel in CORE:
        found = {m for m in imported_modules(SRC / rel) if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)}
        assert not found, f"{rel} imports {found}"


def test_only_plots_imports_matplotlib():
    for path in SRC.rglob("*.py"):
        if path.name != "plots.py":
            assert not any(m.startswith("matplotlib") for m in imported_modules(path)), path
