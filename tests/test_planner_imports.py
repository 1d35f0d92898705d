"""planner/obstacles is a library the planners use; it imports no planner package, and
planner/behavioral and planner/obstacles hide no import of each other inside a function (the
way the cycle between them used to be got round)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "planner"
PLANNER_PACKAGES = ("planner.behavioral", "planner.optimized")


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(module, at module level?) for every absolute import in the file; ``from planner import
    x`` counts as importing ``planner.x`` (x may be a subpackage)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    top = {id(n) for n in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.module, id(node) in top))
            if node.module == "planner":
                out.extend((f"planner.{a.name}", id(node) in top) for a in node.names)
        elif isinstance(node, ast.Import):
            out.extend((a.name, id(node) in top) for a in node.names)
    return out


def test_obstacles_import_no_planner_package() -> None:
    bad = {
        str(f.relative_to(ROOT)): m
        for f in sorted((ROOT / "obstacles").glob("*.py"))
        for m, _ in _imports(f)
        if m.startswith(PLANNER_PACKAGES)
    }
    assert bad == {}


def test_behavioral_and_obstacles_import_each_other_at_module_level_only() -> None:
    hidden = {
        str(f.relative_to(ROOT)): m
        for pkg in ("behavioral", "obstacles")
        for f in sorted((ROOT / pkg).glob("*.py"))
        for m, top in _imports(f)
        if not top and m.startswith(("planner.behavioral", "planner.obstacles"))
    }
    assert hidden == {}


def test_the_thesis_variant_is_registered_from_behavioral() -> None:
    from planner.behavioral import thesis
    from planner.registry import get_planner

    assert get_planner("behavioral-thesis") is thesis.plan
