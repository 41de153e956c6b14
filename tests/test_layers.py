"""The import rules of ``docs/architecture.md``: each layer imports only the layers
below it.  Read from the source (imports under ``TYPE_CHECKING`` are for the type
checker only and are not counted)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "commanding_sensors"

# Groups of modules, named by their dotted path inside the package.
MODELS = {
    "commands",
    "clock",
    "robot",
    "decision",
    "frames",
    "errors",
    "body",
    "description",
    "lifetime",
}
CORE = {"arbitration", "handles"}
SERVER = {"server"}
SENSING = {"sensing"}
REMOTE = {"remote"}
SENSORS = {"sensors"}
CLIENTS = {"clients"}
SIM = {"sim"}
SERIAL = {"serial"}
PIONEER = {"pioneer"}
CREATE2 = {"create2"}
# The experiment tooling, the top layer: its subpackage and the command-line entry points.
TOOLING = {"tooling", "__main__", "emulator", "testing"}

CONTROLLERS = SIM | SERIAL | PIONEER | CREATE2
ABOVE_MODELS = CORE | SERVER | SENSING | REMOTE | SENSORS | CLIENTS | CONTROLLERS | TOOLING

FORBIDDEN: dict[str, set[str]] = {
    # the models know nothing but each other
    **{m: ABOVE_MODELS for m in MODELS},
    # the arbitration core and the handles: models only
    **{m: SERVER | SENSING | REMOTE | SENSORS | CLIENTS | CONTROLLERS | TOOLING for m in CORE},
    "server": SENSING | REMOTE | SENSORS | CLIENTS | CONTROLLERS | TOOLING,
    "sensing": REMOTE | SENSORS | CLIENTS | CONTROLLERS | TOOLING,
    # the server on Zenoh: above the server and the sensing task, below the tooling;
    # the paper's clients run on it unchanged, so it needs none of them
    "remote": SENSORS | CLIENTS | CONTROLLERS | TOOLING,
    # sensor models and the paper's clients read frames; they do not need the server
    "sensors": CORE | SERVER | SENSING | REMOTE | CLIENTS | CONTROLLERS | TOOLING,
    "clients": CORE | SERVER | SENSING | REMOTE | CONTROLLERS | TOOLING,
    # the low-level controllers implement the robot interface and nothing above it
    "sim": ABOVE_MODELS - SIM,
    # (the LABMATE's serial emulator serves the simulator)
    "serial": ABOVE_MODELS - SERIAL - SIM,
    # the Pioneer (ARCOS) controller: models only, beside the simulator and the serial link
    "pioneer": ABOVE_MODELS - PIONEER,
    # the Create 2 (Open Interface) controller: models and the serial layer's links
    "create2": ABOVE_MODELS - CREATE2 - SERIAL,
}

# Known exceptions, each with its reason; the list only shrinks.
ALLOWED = {
    # A higher-level controller: it attaches and detaches clients on the hub.
    ("clients.supervisor", "sensing"),
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The package's modules that ``path`` imports at run time."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    name = _module_name(path)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(tree):
        if id(node) in skip or not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            base = package[: len(package) - (node.level - 1)]
            target = ".".join([*base, *([node.module] if node.module else [])])
        elif node.module and node.module.startswith("commanding_sensors"):
            target = node.module.removeprefix("commanding_sensors").lstrip(".")
        else:
            continue
        found.add(target)
        if not node.module or (node.level and node.module is None):
            found.update(f"{target}.{alias.name}".lstrip(".") for alias in node.names)
    return found


def _group(module: str) -> str:
    return module.split(".")[0]


MODULES = sorted(p for p in PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=_module_name)
def test_each_module_imports_only_the_layers_below_it(path: Path) -> None:
    name = _module_name(path)
    if not name:
        return  # the package's __init__ re-exports the public surface
    forbidden = FORBIDDEN.get(_group(name), set())
    broken = sorted(
        target
        for target in _imports(path)
        if target and _group(target) in forbidden and (name, _group(target)) not in ALLOWED
    )
    assert broken == [], f"{name} imports {broken}, above its layer (docs/architecture.md)"


def test_the_rules_read_real_imports() -> None:
    """The reader is not vacuous: it sees the server's imports."""
    assert {"arbitration", "handles", "robot"} <= _imports(PACKAGE / "server.py")
    assert "server" not in _imports(PACKAGE / "handles.py")  # TYPE_CHECKING only


def test_the_top_level_names_neither_the_tooling_nor_the_test_doubles() -> None:
    """The rule of ``commanding_sensors.__all__`` (its docstring): the public API
    comes from the layers below the tooling, and importing the package imports
    neither the tooling, nor the test doubles, nor matplotlib."""
    import commanding_sensors

    for name in commanding_sensors.__all__:
        module = getattr(getattr(commanding_sensors, name), "__module__", None) or name
        assert not module.startswith(("commanding_sensors.tooling", "commanding_sensors.testing"))
    loaded = subprocess.run(
        [sys.executable, "-c", "import sys, commanding_sensors; print(*sorted(sys.modules))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert not [m for m in loaded if m.startswith(("matplotlib", "commanding_sensors.tooling"))]
    assert not [m for m in loaded if m.startswith(("zenoh", "commanding_sensors.remote"))]
    assert "commanding_sensors.testing" not in loaded
