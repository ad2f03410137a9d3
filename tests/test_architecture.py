"""The package's shape: no import cycles between its modules, and the layers of
docs/ARCHITECTURE.md (a lower layer never imports a higher one), read from the source by ``ast``.

Imports inside functions count too (a lazy import is still a dependency), except those under
``if TYPE_CHECKING:``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "torch_hyper"

#: layer of each top-level module or subpackage (higher imports lower only)
LAYERS = {
    "_series": 0,
    "_riccati": 0,
    "_checks": 0,
    "_reuse": 0,
    "_constants": 0,
    "_xml": 0,
    "baselines": 0,
    "_tensor": 1,
    "rules": 1,
    "_lift": 1,
    "_jet": 1,
    "_normalise": 2,
    "_se3": 2,
    "_quadrature": 2,
    "_origin": 2,
    "chain": 3,
    "_chain": 3,
    "trajectory": 4,
    "losses": 4,
    "dynamics": 4,
    "pk": 4,
    "robots": 4,
    "profile": 5,
    "table1": 5,
    "_release": 5,
    "cli": 6,
    "__main__": 6,
}


#: the one upward dependency, deferred to call time: ``ScrewChain.from_pk`` (a public name since
#: the first release) hands a pk chain to ``torch_hyper.pk``; chain never imports pk at load time
DEFERRED_UPWARD = {("torch_hyper.chain._screw", "torch_hyper.pk")}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """torch_hyper modules imported by one source file (absolute names)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for n in ast.walk(node))
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("torch_hyper"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("torch_hyper"):
                continue
            out.add(mod)
            for a in node.names:  # `from . import x` imports a submodule
                out.add(f"{mod}.{a.name}")
    return out


def _graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in PKG.rglob("*.py")}
    return {m: {i for i in _imports(p) if i in files and i != m} for m, p in files.items()}


def _top(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_top_level_module_has_a_layer():
    tops = {_top(m) for m in _graph()} - {""}
    assert tops <= set(LAYERS), f"add to LAYERS (and docs/ARCHITECTURE.md): {tops - set(LAYERS)}"


def test_lower_layers_never_import_higher_ones():
    bad = []
    for mod, deps in _graph().items():
        if _top(mod) not in LAYERS:
            continue
        for dep in deps:
            if (mod, dep) in DEFERRED_UPWARD:
                continue
            if _top(dep) in LAYERS and LAYERS[_top(dep)] > LAYERS[_top(mod)]:
                bad.append(f"{mod} -> {dep}")
    assert not bad, "layer violations:\n" + "\n".join(sorted(bad))


def test_no_import_cycles():
    graph = _graph()
    # a package's __init__ re-exporting its own submodules is not a cycle of concerns
    for mod in graph:
        graph[mod] = {d for d in graph[mod] if not (d.startswith(mod + ".") and mod in graph)}
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                cycles.append(stack[stack.index(dep) :] + [dep])
            elif dep not in state:
                visit(dep, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize("path", sorted(PKG.rglob("*.py")), ids=lambda p: str(p.relative_to(PKG)))
def test_modules_stay_small(path: Path):
    # one concern per module: the largest ones hold a single family or kernel
    assert len(path.read_text().splitlines()) <= 600, f"{path} has grown past 600 lines: split it"
