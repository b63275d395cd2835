"""Layers import only downward (docs/architecture.md, "Layers"): every import in the package, lazy ones
inside functions included, goes to the same layer or a lower one, and no two modules import each
other at import time."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "swq_gym"

#: Layer of each top-level module or subpackage (docs/architecture.md's table, lowest first). A module
#: named ``cli`` anywhere is the command-line layer.
LAYERS: list[tuple[str, ...]] = [
    ("_types", "_cache", "_io", "errors", "_numba_cache", "paper", "_blas", "_procs",
     "elementwise"),  # foundations
    ("model", "systems", "robustness"),  # model (robustness: perturbed copies of a model)
    ("timing", "scenarios", "flows", "matrices", "bounds", "quantizer", "features",
     "rules", "attackers", "budget_laws"),  # time, flows (attackers: the scripted rules, once)
    ("strategies",),  # laws
    ("loop", "engines", "plotting"),  # engines (and drawing their traces)
    ("analysis",),
    ("adversary",),
    ("envs", "game"),
    ("experiments",),
    ("cli", "bench", "bench_envs", "warm", "__init__"),  # command line, benchmarks, the package
]
LAYER = {name: i for i, names in enumerate(LAYERS) for name in names}
TOP = len(LAYERS) - 1


def _module(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> int:
    parts = module.split(".")
    if parts[-1] == "cli":
        return TOP
    if len(parts) == 1:
        return LAYER["__init__"]
    if parts[1] not in LAYER:
        raise AssertionError(f"module {module} has no layer: add it to LAYERS in {__file__}")
    return LAYER[parts[1]]


def _imports(path: Path, lazy: bool) -> list[tuple[int, str]]:
    """(line, imported swq_gym module) of every import in ``path`` (``lazy``: also those inside
    functions; else module level only, the ones that run at import time)."""
    mod = _module(path)
    pkg = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    nodes = ast.walk(tree) if lazy else iter(tree.body)
    out = []
    for node in nodes:
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("swq_gym"):
                continue
            for a in node.names:  # "from .. import matrices" imports the module swq_gym.matrices
                sub = f"{target}.{a.name}"
                out.append((node.lineno, sub if _exists(sub) else target))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("swq_gym")]
    return out


def _exists(module: str) -> bool:
    p = PKG.parent.joinpath(*module.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


FILES = sorted(PKG.rglob("*.py"))


def test_every_module_has_a_layer() -> None:
    for f in FILES:
        _layer(_module(f))


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(PKG)))
def test_imports_point_down(path: Path) -> None:
    mod = _module(path)
    me = _layer(mod)
    up = [f"line {ln}: {t} (layer {_layer(t)})" for ln, t in _imports(path, lazy=True)
          if _layer(t) > me]
    assert not up, f"{mod} (layer {me}) imports upward: {up}"


def test_no_import_cycles_at_import_time() -> None:
    graph = {_module(f): {t for _, t in _imports(f, lazy=False)} - {_module(f)} for f in FILES}
    seen: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        seen[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if t not in graph:
                continue
            if seen.get(t) == 1 and not m.startswith(t + ".") and not _parent_init(t, m):
                cycle = stack[stack.index(t):] + [t]
                raise AssertionError(f"import cycle: {' -> '.join(cycle)}")
            if t not in seen:
                visit(t)
        stack.pop()
        seen[m] = 2

    for m in sorted(graph):
        if m not in seen:
            visit(m)


def _parent_init(pkg: str, m: str) -> bool:
    """A package's ``__init__`` importing its own submodules is not a cycle."""
    return m.startswith(pkg + ".")
