"""The package layout the README describes: imports point down, and the DATS core does no I/O."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).parents[1] / "lerobot_triman"
CORE = {
    "processors/dats": (
        "ticks",
        "graph",
        "annotations",
        "schedule",
        "timeline",
        "construct",
        "audit",
        "arm_map",
        "report",
        "language",
    ),
    "processors/annotate": ("activity", "grouping", "edges", "templates", "propose"),
}
# What the core may import besides itself: pure standard-library modules, NumPy and the CP-SAT solver.
CORE_ALLOWED = {
    "collections",
    "dataclasses",
    "functools",
    "itertools",
    "json",
    "math",
    "statistics",
    "time",
    "numpy",
    "ortools",
}


def imported_modules(path: Path) -> set[str]:
    """Absolute names of the modules a file imports, relative imports resolved against its package."""
    package = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts[:-1])
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            names.add(".".join(filter(None, (base, node.module))))
    return names


def test_nothing_below_the_scripts_imports_them():
    """Commands sit on top: a processor, robot or teleoperator never imports `lerobot_triman.scripts`."""
    offenders = {
        str(path.relative_to(PACKAGE)): sorted(
            m for m in imported_modules(path) if m.startswith("lerobot_triman.scripts")
        )
        for path in PACKAGE.rglob("*.py")
        if "scripts" not in path.relative_to(PACKAGE).parts
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_the_cores_import_no_io():
    """The DATS core and the annotation proposal's core read like the equations: no files, datasets or network."""
    core = {f"lerobot_triman.{folder.replace('/', '.')}.{name}" for folder, names in CORE.items() for name in names}
    for folder, names in CORE.items():
        for name in names:
            outside = {
                m
                for m in imported_modules(PACKAGE / folder / f"{name}.py")
                if m not in core and m.split(".")[0] not in CORE_ALLOWED
            }
            assert outside == set(), f"{folder}/{name}"
