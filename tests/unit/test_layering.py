"""The layering rules of docs/architecture.md, checked on the source (``ast``, nothing is imported).

1. The control law knows no I/O: ``control``, ``hydraulics``, ``trajectory`` and ``safety`` import only
   pure standard-library modules and the package's other pure modules (``params``, ``errors`` and each other);
   no python-can, sockets, files, clocks, processes, and none of ``io``, ``rt``, ``service``, ``sim``,
   ``commands``, ``config``.
2. ``io`` never imports ``sim`` (the simulator implements io's interface, not the reverse).
3. No import cycles between the package's modules, counting every import (at module level or inside a
   function): a lazy import hides a cycle from the interpreter, not from the reader.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2] / "presscontrol"

PURE_PACKAGES = ("presscontrol.control", "presscontrol.hydraulics", "presscontrol.trajectory", "presscontrol.safety")
PURE_ALLOWED_OWN = PURE_PACKAGES + ("presscontrol.params", "presscontrol.errors")
PURE_STDLIB = {
    "__future__", "math", "cmath", "dataclasses", "typing", "types", "enum", "bisect", "operator", "difflib",
    "abc", "collections", "functools", "itertools", "numbers", "array", "struct", "copy", "warnings",
}


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: pathlib.Path) -> list[tuple[str, int]]:
    """(imported module, line) for every import statement in the file, relative imports resolved."""
    name = _module_name(path)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            out.extend((a.name, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((mod, node.lineno))
            # `from presscontrol.x import y` may name a submodule y
            for a in node.names:
                sub = f"{mod}.{a.name}"
                if (ROOT.parent / (sub.replace(".", "/") + ".py")).exists() or (
                    ROOT.parent / sub.replace(".", "/") / "__init__.py"
                ).exists():
                    out.append((sub, node.lineno))
    return out


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}
IMPORTS = {name: _imports(path) for name, path in MODULES.items()}


def _in(mod: str, prefixes) -> bool:
    return any(mod == p or mod.startswith(p + ".") for p in prefixes)


@pytest.mark.parametrize("name", sorted(n for n in MODULES if _in(n, PURE_PACKAGES)))
def test_the_control_law_knows_no_io(name):
    bad = []
    for mod, line in IMPORTS[name]:
        if mod.startswith("presscontrol"):
            if not _in(mod, PURE_ALLOWED_OWN):
                bad.append(f"line {line}: {mod}")
        elif mod.split(".")[0] not in PURE_STDLIB:
            bad.append(f"line {line}: {mod}")
    assert not bad, f"{MODULES[name]} imports outside the pure layer: {bad}"


@pytest.mark.parametrize("name", sorted(n for n in MODULES if _in(n, ("presscontrol.io",))))
def test_io_never_imports_sim(name):
    bad = [f"line {line}: {mod}" for mod, line in IMPORTS[name] if _in(mod, ("presscontrol.sim",))]
    assert not bad, f"{MODULES[name]} imports the simulator: {bad}"


def _own_graph() -> dict[str, set[str]]:
    graph = {}
    for name, imports in IMPORTS.items():
        deps = set()
        for mod, _ in imports:
            if mod in MODULES and mod != name:
                # importing a package's submodule also runs the package's __init__, which is not an edge here:
                # `import presscontrol.control.edo` from inside presscontrol.control is the package's own business
                deps.add(mod)
        graph[name] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _is_package_child_edge(a: str, b: str) -> bool:
    """A package's __init__ re-exporting its own submodule, which imports a sibling through the package."""
    return b.startswith(a + ".") or a.startswith(b + ".")


def test_no_import_cycles():
    graph = _own_graph()
    # a package and its own submodules import each other by design (the __init__ re-exports); not a cycle
    graph = {a: {b for b in deps if not _is_package_child_edge(a, b)} for a, deps in graph.items()}
    cycles = _cycles(graph)
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_checks_see_the_package():
    """The checks above read real files: a broken path would make them pass vacuously."""
    assert "presscontrol.control.edo" in MODULES and "presscontrol.io.can" in MODULES
    assert any(mod == "presscontrol.params" for mod, _ in IMPORTS["presscontrol.control.edo"])
    assert any(mod == "can" for mod, _ in IMPORTS["presscontrol.io.can"])
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": set()}) == [["a", "b"]]
