"""The rules of the house, checked on the source: every LeafSystem keeps its state in the Context
(nothing on `self` changes after `__init__`), and the wings of the package import each other only
in the direction the diagram goes."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "teleop_drake"

# Calls that change a container in place: `self.events.append(e)` changes the system as surely as
# `self.events = [...]` does.
MUTATING_METHODS = {"append", "extend", "insert", "pop", "popitem", "remove", "clear", "add",
                    "discard", "setdefault", "sort", "reverse"}


def _modules() -> dict[Path, ast.Module]:
    return {path: ast.parse(path.read_text(), str(path)) for path in sorted(PACKAGE.rglob("*.py"))}


def leaf_system_classes(modules: dict[Path, ast.Module]) -> list[tuple[Path, ast.ClassDef]]:
    """Every class in the package that derives, directly or through package classes, from
    Drake's LeafSystem (bases are matched by name, so `OperatorSource` subclasses count)."""
    classes = {}
    for path, tree in modules.items():
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                classes[node.name] = (path, node)

    def is_leaf(name: str, seen: frozenset = frozenset()) -> bool:
        if name == "LeafSystem":
            return True
        if name not in classes or name in seen:
            return False
        bases = [ast.unparse(b).split(".")[-1] for b in classes[name][1].bases]
        return any(is_leaf(b, seen | {name}) for b in bases)

    return [classes[name] for name in sorted(classes) if is_leaf(name)]


def _touches_self(node: ast.AST) -> str | None:
    """`attr` if `node` (an assignment target) is `self.attr`, `self.attr.x`, `self.attr[i]`, ..."""
    for sub in ast.walk(node):
        if isinstance(sub, ast.Attribute) and isinstance(sub.value, ast.Name) and sub.value.id == "self":
            return sub.attr
    return None


def self_mutations(cls: ast.ClassDef) -> list[str]:
    """Where a method of `cls` other than `__init__` assigns to, deletes or mutates in place an
    attribute of `self`, as "Class.method line N: self.attr"."""
    found = []
    for method in cls.body:
        if not isinstance(method, ast.FunctionDef | ast.AsyncFunctionDef) or method.name == "__init__":
            continue
        for node in ast.walk(method):
            targets = []
            if isinstance(node, ast.Assign | ast.Delete):
                targets = node.targets
            elif isinstance(node, ast.AugAssign | ast.AnnAssign):
                targets = [node.target]
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                  and node.func.attr in MUTATING_METHODS
                  and isinstance(node.func.value, ast.Attribute | ast.Subscript)):
                targets = [node.func.value]
            for target in targets:
                attr = _touches_self(target)
                if attr is not None:
                    found.append(f"{cls.name}.{method.name} line {node.lineno}: self.{attr}")
    return found


def test_no_leaf_system_changes_self_after_init():
    modules = _modules()
    systems = leaf_system_classes(modules)
    assert len(systems) > 20  # the walk found the package's systems, not an empty list
    problems = [f"{path.relative_to(PACKAGE.parent)}: {p}"
                for path, cls in systems for p in self_mutations(cls)]
    assert not problems, "state outside the Context:\n" + "\n".join(problems)


@pytest.mark.parametrize("body, caught", [
    ("def _update(self, context):\n        self.count = 1", True),
    ("def _update(self, context):\n        self.count += 1", True),
    ("def _update(self, context):\n        self._s.held = 3", True),
    ("def _publish(self, context):\n        self.events.append(1)", True),
    ("def _publish(self, context):\n        self.cache[0] = 1", True),
    ("def _calc(self, context, out):\n        out.set_value(self._x + 1)", False),
    ("def _calc(self, context, out):\n        local = []\n        local.append(self._x)", False),
])
def test_the_check_catches_what_it_should(body, caught):
    source = f"class S(LeafSystem):\n    def __init__(self):\n        self._x = 0\n    {body}\n"
    ((_, cls),) = leaf_system_classes({Path("s.py"): ast.parse(source)})
    assert bool(self_mutations(cls)) == caught


# Which wings each wing may import (besides itself and the plain modules everyone may use).
# The diagram flows operator -> control -> station, with assistance beside control and views and
# study watching; the types that cross between them live in messages.py.
SHARED = {"messages", "frames", "se3", "robot", "scenario", "errors"}
ALLOWED = {
    "robot": set(),
    "assist": set(),
    "control": set(),
    "operators": {"assist", "clutter"},  # the scripted and synthetic operators plan with assist
    "viz": {"clutter"},
    "station": {"clutter"},
    "clutter": {"station"},  # settling the clutter runs the station's plant
}


def _imported_wings(tree: ast.Module) -> set[str]:
    wings = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("teleop_drake."):
            wings.add(node.module.split(".")[1])
    return wings


@pytest.mark.parametrize("wing", sorted(ALLOWED))
def test_wings_import_only_downstream(wing):
    paths = [PACKAGE / f"{wing}.py"] if (PACKAGE / f"{wing}.py").exists() else \
        sorted((PACKAGE / wing).rglob("*.py"))
    assert paths
    problems = []
    for path in paths:
        extra = _imported_wings(ast.parse(path.read_text())) - SHARED - ALLOWED[wing] - {wing}
        if extra:
            problems.append(f"{path.relative_to(PACKAGE.parent)} imports {sorted(extra)}")
    assert not problems, "\n".join(problems)


def test_the_algorithms_import_without_drake():
    """The planners, the collision filters and the shared types run where Drake is absent (the GPU
    machine runs the filter's benchmark with Warp alone): none imports pydrake at module level."""
    import subprocess
    import sys

    modules = ["teleop_drake.messages", "teleop_drake.assist.grasp", "teleop_drake.assist.place",
               "teleop_drake.assist.implicit", "teleop_drake.assist.collision.warp_filter",
               "teleop_drake.assist.collision.reference", "teleop_drake.robot.model",
               "teleop_drake.operators.person"]
    code = "import sys; sys.modules['pydrake'] = None\n" + "".join(f"import {m}\n" for m in modules)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
