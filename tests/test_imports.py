"""The package's layering: each subpackage imports only the ones below it, with no cycles at all
(function-level imports included), and the small public surface `import clcot_kit as ck` gives."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "clcot_kit"
LAYERS = {"core": 0, "sim": 1, "demos": 2, "hcot": 3, "training": 4}
"""Rank of each stage subpackage: data flows from lower to higher ranks only. Top-level modules
(`__init__`, `__main__`, `pipeline`) rank above every stage."""
TOP = 9


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imported_modules(path: Path) -> set[str]:
    """Every clcot_kit module `path` imports, at any depth of the code (functions too)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("clcot_kit")}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("clcot_kit"):
            for alias in node.names:  # `from clcot_kit.sim import viz` imports the module viz
                sub = f"{node.module}.{alias.name}"
                found.add(sub if sub in MODULES else node.module)
    return found


GRAPH = {name: imported_modules(path) for name, path in MODULES.items()}


def rank(name: str) -> int:
    parts = name.split(".")
    return LAYERS.get(parts[1], TOP) if len(parts) > 1 else TOP


def test_every_import_points_down_the_layers() -> None:
    upward = [f"{m} -> {d}" for m, deps in GRAPH.items() for d in deps if rank(d) > rank(m)]
    assert upward == []


def _cycle_from(start: str) -> list[str] | None:
    stack = [(start, [start])]
    while stack:
        node, path = stack.pop()
        for dep in GRAPH.get(node, ()):
            if dep == start:
                return path + [dep]
            if dep not in path and dep in GRAPH and rank(dep) == rank(start):
                stack.append((dep, path + [dep]))
    return None


@pytest.mark.parametrize("name", sorted(n for n in MODULES if rank(n) < TOP))
def test_no_import_cycles(name: str) -> None:
    # a module importing its own package's __init__ (which imports the module) is a cycle too
    assert _cycle_from(name) is None


@pytest.mark.parametrize("name", ["prompts", "confidence", "qa", "annotate", "datasets"])
def test_annotation_does_not_import_the_env_for_action_names(name: str) -> None:
    assert "clcot_kit.sim.env" not in GRAPH[f"clcot_kit.hcot.{name}"]


def test_public_names_are_short_and_stages_reachable() -> None:
    import clcot_kit as ck

    for name in ("ObjectNavEnv", "get_preset", "load_demos", "ACTION_NAMES", "run_dir"):
        assert hasattr(ck, name), name
    assert ck.hcot.confidence.weight(0.5, 10.0, 0.5) == pytest.approx(0.5)
    assert ck.demos.cleaning.scene_type is not None
    assert ck.ACTION_NAMES[ck.core.actions.TURN_LEFT] == "turn_left"
    for sub in (ck.core, ck.sim, ck.demos, ck.hcot):
        assert "Data flow" in sub.__doc__ and "Public names" in sub.__doc__
