"""The layout stays easy to change: no module above ~400 lines, no class above ~150, no import cycle."""

from __future__ import annotations

import ast

from cosim_helpers import ROOT

PACKAGE = ROOT / "vdm_traffic"
MAX_MODULE_LINES, MAX_CLASS_LINES = 400, 160


def _modules() -> dict[str, ast.Module]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        out[name] = ast.parse(path.read_text(), str(path))
    return out


def test_modules_and_classes_stay_small():
    too_big = []
    for name, tree in _modules().items():
        lines = max((getattr(n, "end_lineno", 0) or 0) for n in ast.walk(tree))
        if lines > MAX_MODULE_LINES:
            too_big.append(f"{name}: {lines} lines")
        too_big += [f"{name}.{c.name}: {c.end_lineno - c.lineno + 1} lines" for c in ast.walk(tree)
                    if isinstance(c, ast.ClassDef) and c.end_lineno - c.lineno + 1 > MAX_CLASS_LINES]
    assert not too_big


def test_no_import_cycles():
    """Every `vdm_traffic` import, at module level or inside functions, forms no cycle."""
    modules = _modules()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, tree in modules.items():
        for node in ast.walk(tree):
            targets = [node.module] if isinstance(node, ast.ImportFrom) and node.module else \
                [a.name for a in node.names] if isinstance(node, ast.Import) else []
            graph[name] |= {t for t in targets if t in modules and t != name}
    cycles, done = [], set()

    def visit(node: str, stack: list[str]) -> None:
        for nxt in graph[node]:
            if nxt in stack:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in done:
                visit(nxt, stack + [nxt])
        done.add(node)

    for name in graph:
        if name not in done:
            visit(name, [name])
    assert not cycles
