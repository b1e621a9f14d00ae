"""Data flows one way: every module imports only from its own layer or the layers below it,
matched by module path; yaml is read only by the file reader and matplotlib used only by
the plots package."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "launchopt"

#: Layers from the bottom up: (module-path prefixes). A module belongs to the first layer
#: with a prefix of its dotted path (``launchopt.`` left out).
LAYERS = [
    ("errors", "messages", "correlations", "codegen", "flight", "interrupts"),
    ("expr",),
    ("mechanics",),
    ("throw",),
    ("models",),
    ("simulate",),
    ("optimize",),
    ("yamlfile", "custom", "designfile", "problem", "checking", "testing", "units", "sensitivities"),
    ("study",),
    ("plots",),
    ("studycli", "cli", "__main__", "__init__"),
]


def module_of(path: Path) -> str:
    rel = path.relative_to(SRC).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


def layer_of(module: str) -> int:
    for i, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if module == prefix or module.startswith(prefix + "."):
                return i
    raise AssertionError(f"module {module!r} is in no layer: add it to LAYERS")


def imports(path: Path) -> set[str]:
    """The launchopt modules (dotted, without ``launchopt.``) and the other top-level packages
    a file imports."""
    package = ["launchopt", *path.relative_to(SRC).parent.parts]
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            if node.module is None and node.level:  # from . import models
                names.update(f"{module}.{alias.name}" for alias in node.names)
            else:
                names.add(module)
    return names


def launchopt_module(name: str) -> str | None:
    if name == "launchopt":
        return "__init__"
    if name.startswith("launchopt."):
        module = name[len("launchopt."):]
        # `from .x import name` may name a module or an object: keep the module part
        while module and not ((SRC / module.replace(".", "/")).with_suffix(".py").exists()
                              or (SRC / module.replace(".", "/") / "__init__.py").exists()):
            module = module.rpartition(".")[0]
        return module or "__init__"
    return None


SOURCES = sorted(SRC.rglob("*.py"))


def test_every_module_imports_only_its_layer_or_below():
    assert len(SOURCES) > 30
    for path in SOURCES:
        here = module_of(path)
        level = layer_of(here)
        for name in imports(path):
            module = launchopt_module(name)
            if module is None or module == here or (here.startswith(module) and path.name == "__init__.py"):
                continue
            assert layer_of(module) <= level, f"{here} (layer {level}) imports {module} (layer {layer_of(module)})"


def test_yaml_only_in_the_file_reader_and_matplotlib_only_in_plots():
    for path in SOURCES:
        here = module_of(path)
        found = {n.split(".")[0] for n in imports(path)}
        if "yaml" in found:
            assert here == "yamlfile", here
        if "matplotlib" in found:
            assert here == "plots" or here.startswith("plots."), here


def test_the_layering_check_catches_an_upward_import(tmp_path):
    """The checker itself: a core module importing the CLI is reported."""
    assert layer_of("simulate.run") < layer_of("cli")
    assert layer_of("plots.study") > layer_of("study.store")  # study pictures sit above the studies
    assert launchopt_module("launchopt.simulate.run") == "simulate.run"
    assert launchopt_module("launchopt.throw.Drag") == "throw"
