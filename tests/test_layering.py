"""The package layering the guide fixes, checked on the source's import statements."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

FORBIDDEN = {
    "planner": {"mission", "link", "replay"},  # the pure core
    "link": {"planner", "mission", "replay"},  # speaks MAVLink/CAN, knows no planner
    "replay": {"link", "mission"},  # reads logs, never live links
    "geodesy": {"planner", "mission", "link", "replay"},  # the shared leaf
}


def imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_respect_layering(package: str) -> None:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"{package}/ has no modules"
    offenders = {
        str(f.relative_to(ROOT)): sorted(imported_packages(f) & FORBIDDEN[package]) for f in files
    }
    offenders = {k: v for k, v in offenders.items() if v}
    assert not offenders, f"layering broken: {offenders}"


IO_CALLS = {
    "open",
    "read_text",
    "write_text",
    "read_bytes",
    "write_bytes",
    "savetxt",
    "loadtxt",
    "savez",
    "tofile",
    "fromfile",
    "mkdir",
    "unlink",
    "rmdir",
}


def called_names(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            names.add(f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", ""))
    return names


def test_planner_does_no_io() -> None:
    """planner/ is pure: no file, socket, subprocess or OS use."""
    banned = {
        "socket",
        "subprocess",
        "pymavlink",
        "can",
        "mcap",
        "os",
        "pathlib",
        "shutil",
        "json",
        "pickle",
        "tempfile",
    }
    for f in sorted((ROOT / "planner").rglob("*.py")):
        assert not (imported_packages(f) & banned), f
        assert not (called_names(f) & IO_CALLS), (f, called_names(f) & IO_CALLS)
