"""The package layout: the core imports no periphery at module level, and no two modules import
each other (directly or lazily), except for type annotations."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOOLKIT = ROOT / "toolkit"
PERIPHERY = ("bench", "viz", "cli")


def _module_name(path: Path) -> str:
    if path.is_relative_to(ROOT / "plugins"):
        return "hiercorr.plugins." + path.stem
    parts = path.relative_to(TOOLKIT).with_suffix("").parts
    parts = parts[:-1] if parts[-1] == "__init__" else parts
    return ".".join(("hiercorr", *parts))


def _imports(path: Path) -> dict[str, bool]:
    """Modules of hiercorr that ``path`` imports -> whether at module level (not in a function
    and not under ``if TYPE_CHECKING``)."""
    tree = ast.parse(path.read_text())
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out: dict[str, bool] = {}
    typing_only: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            typing_only |= {id(n) for n in ast.walk(node)}
    top = {id(n) for n in tree.body} | {id(n) for stmt in tree.body if isinstance(stmt, (ast.Try, ast.If))
                                        for n in ast.walk(stmt)}
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        targets: list[str] = []
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = package.split(".")
                base = ".".join(pkg[: len(pkg) - node.level + 1] + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        for t in targets:
            if t.startswith("hiercorr"):
                out[t] = out.get(t, False) or id(node) in top
    return out


MODULES = {_module_name(p): p for p in [*TOOLKIT.rglob("*.py"), *(ROOT / "plugins").glob("*.py")]}


def _resolve(target: str) -> str | None:
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


def test_no_two_modules_import_each_other():
    graph = {m: {r for t in _imports(p) if (r := _resolve(t)) and r != m} for m, p in MODULES.items()}
    graph = {m: {r for r in deps if not r.endswith("__init__") and r != "hiercorr"} for m, deps in graph.items()}
    cycles = sorted({tuple(sorted((a, b))) for a, deps in graph.items() for b in deps if a in graph.get(b, ())})
    assert not cycles, f"modules that import each other: {cycles}"


CORE = sorted(m for m, p in MODULES.items() if p.parent == TOOLKIT and p.name != "__init__.py")


@pytest.mark.parametrize("module", CORE)
def test_the_core_imports_no_periphery_at_module_level(module):
    top = [t for t, at_top in _imports(MODULES[module]).items() if at_top]
    bad = [t for t in top if t.count(".") >= 1 and t.split(".")[1] in PERIPHERY]
    assert not bad, f"{module} imports {bad} at module level; the core must not depend on the periphery"


def test_errors_live_in_one_module():
    offenders = []
    for name, path in MODULES.items():
        if name == "hiercorr.errors":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and any(
                    isinstance(b, ast.Name) and b.id.endswith(("Error", "Exception")) for b in node.bases):
                offenders.append(f"{name}.{node.name}")
    assert not offenders, f"exception classes outside hiercorr.errors: {offenders}"
