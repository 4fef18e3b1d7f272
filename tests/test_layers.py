"""The import structure: catviz's packages form layers that import downward only, and no
two modules import each other, directly or round a loop.

Read from the source with ``ast`` (nothing is imported), every ``import catviz...`` and
``from catviz... import`` counted, including those inside functions (a lazy import is
still a dependency). The layer list below is the one place the intended structure is
written down; docs/development.md draws it.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "catviz"

#: Bottom to top. A unit is a top-level module or subpackage of catviz (``__init__``: the
#: package itself, which holds only ``__version__``); a unit may import units of its own
#: layer or below, never above.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("__init__", "core"),  # the leaf utilities (catviz/core/: errors, atomic, paths, ...)
    ("jobs", "catalog", "geometry"),
    ("config", "perception"),
    ("profiles",),
    ("io", "cat", "planner"),
    ("synth", "pipeline", "scoring"),
    ("labels", "viz", "vlm"),
    ("train",),
    ("eval", "export"),
    ("replay", "drive"),
    ("cli",),
)


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports(path: Path) -> set[str]:
    """The catviz modules ``path`` imports (``from catviz.x import y``: catviz.x, or
    catviz.x.y when that is a module)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("catviz")}
        elif (
            isinstance(node, ast.ImportFrom)
            and node.level == 0
            and node.module
            and node.module.startswith("catviz")
        ):
            out.add(node.module)
            for a in node.names:
                sub = PACKAGE.parent / Path(*f"{node.module}.{a.name}".split("."))
                if sub.with_suffix(".py").is_file() or (sub / "__init__.py").is_file():
                    out.add(f"{node.module}.{a.name}")
    return out


def graph() -> dict[str, set[str]]:
    return {module_name(p): imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


def unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_every_unit_is_in_one_layer():
    units = {unit(m) for m in graph()}
    listed = [u for layer in LAYERS for u in layer]
    assert len(listed) == len(set(listed)), "a unit listed twice"
    assert units <= set(listed), f"not in LAYERS: {sorted(units - set(listed))}"


def test_packages_import_downward_only():
    rank = {u: i for i, layer in enumerate(LAYERS) for u in layer}
    upward = sorted(
        f"{a} -> {b}"
        for a, bs in graph().items()
        for b in bs
        if unit(a) != unit(b) and rank[unit(b)] > rank[unit(a)]
    )
    assert not upward, "imports from a lower layer to a higher one:\n" + "\n".join(upward)


def test_no_import_circles():
    g = graph()
    g = {a: {b for b in bs if b in g and b != a} for a, bs in g.items()}
    # a package's __init__ importing its own modules is how it hands names on, not a loop
    g = {a: {b for b in bs if not b.startswith(a + ".")} for a, bs in g.items()}
    seen: dict[str, int] = {}  # 1 = on the stack, 2 = done
    loops: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        seen[node] = 1
        for nxt in sorted(g[node]):
            if seen.get(nxt) == 1:
                loops.append([*stack[stack.index(nxt) :], nxt])
            elif nxt not in seen:
                visit(nxt, [*stack, nxt])
        seen[node] = 2

    for start in sorted(g):
        if start not in seen:
            visit(start, [start])
    assert not loops, "import circles:\n" + "\n".join(" -> ".join(c) for c in loops)


def test_the_checker_sees_a_planted_upward_import_and_circle(tmp_path, monkeypatch):
    """The checks above can fail: a fake package with one upward import and one loop."""
    fake = tmp_path / "catviz"
    for name, body in {
        "__init__.py": "",
        "core/__init__.py": "",
        "core/errors.py": "import catviz.cli\n",
        "cli.py": "from catviz.core import errors\n",
    }.items():
        (fake / name).parent.mkdir(parents=True, exist_ok=True)
        (fake / name).write_text(body)
    monkeypatch.setattr(__import__(__name__), "PACKAGE", fake)
    g = graph()
    assert g["catviz.core.errors"] == {"catviz.cli"} and g["catviz.cli"] >= {"catviz.core.errors"}
    for check in (test_packages_import_downward_only, test_no_import_circles):
        try:
            check()
        except AssertionError:
            continue
        raise AssertionError(f"{check.__name__} missed the planted fault")
