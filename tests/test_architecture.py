"""The import rules of docs/architecture.md, read from the source (function-local imports too):
matplotlib only in plotting/, the CLI imported by nothing outside cli/, identification/ free of
atlas/, atlas/ free of ros/."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "atlas_balance"


def _imports(path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports, anywhere in the file."""
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    else:
        parts = parts[:-1]  # a module's own package
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = parts[: len(parts) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            names.add(mod)
            names.update(f"{mod}.{a.name}" for a in node.names)
    return names


MODULES = sorted(PACKAGE.rglob("*.py"))


def _folder(path: Path) -> str:
    return path.relative_to(PACKAGE).parts[0]


def test_the_scan_sees_imports():
    render = _imports(PACKAGE / "atlas" / "render.py")
    assert "atlas_balance.atlas.model" in render and "numpy" in render
    assert "matplotlib.pyplot" in _imports(PACKAGE / "plotting" / "_mpl.py")  # inside a function


@pytest.mark.parametrize("path", [p for p in MODULES if _folder(p) != "plotting"], ids=lambda p: str(p.relative_to(PACKAGE)))
def test_only_plotting_imports_matplotlib(path):
    assert not [n for n in _imports(path) if n == "matplotlib" or n.startswith("matplotlib.")]


@pytest.mark.parametrize("path", [p for p in MODULES if _folder(p) not in ("cli", "__main__.py")],
                         ids=lambda p: str(p.relative_to(PACKAGE)))
def test_nothing_outside_cli_imports_the_cli(path):
    assert not [n for n in _imports(path) if n.startswith("atlas_balance.cli")]


@pytest.mark.parametrize("path", sorted((PACKAGE / "identification").glob("*.py")), ids=lambda p: p.name)
def test_identification_does_not_import_atlas(path):
    assert not [n for n in _imports(path) if n.startswith("atlas_balance.atlas")]


@pytest.mark.parametrize("path", sorted((PACKAGE / "atlas").glob("*.py")), ids=lambda p: p.name)
def test_atlas_does_not_import_ros(path):
    """ros/ drives the 3D loop (ros.plants.AtlasPlant), never the reverse: the joint mapping
    both use lives below both (identification.mapping)."""
    assert not [n for n in _imports(path) if n == "atlas_balance.ros" or n.startswith("atlas_balance.ros.")]


ROS_NODE_MODULES = {"ros/controller_node.py", "ros/sim_node.py", "ros/fastio.py"}


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_only_the_ros_node_modules_import_rclpy_or_ros_messages(path):
    """rclpy and the ROS message packages are the ``ros`` extra: imported by the node modules
    alone (the mapping, validation, watchdog and plants stay plain Python, testable without)."""
    ros_pkgs = ("rclpy", "sensor_msgs", "std_msgs", "rosgraph_msgs", "builtin_interfaces", "lifecycle_msgs")
    uses = {m for m in _imports(path) if m.split(".")[0] in ros_pkgs}
    if str(path.relative_to(PACKAGE)) not in ROS_NODE_MODULES:
        assert not uses, f"{path.relative_to(PACKAGE)} imports {sorted(uses)}"
