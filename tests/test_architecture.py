"""The dependency order of docs/architecture.md, read from the source (every import, function-local
ones too): a module imports only its own folder and the layers below its own, except the
commented exceptions of ALLOWED; matplotlib only in plotting/, rclpy and the ROS messages only in
the ROS node modules, the optional dependencies only inside the functions that need them."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "atlas_balance"

#: the layers, bottom up (docs/architecture.md, "Layers", states the same table): a folder or
#: module imports its own folder and the layers below its own, never its own layer's others or
#: one above. ``__init__.py`` is the package's own (the public API of model, controllers and
#: simulation); ``rules.py`` holds the value rules every layer checks.
LAYERS = (
    ("errors.py",),
    ("sizes.py", "output.py", "progress.py", "layout.py"),
    ("rules.py",),
    ("model",),
    ("controllers",),
    ("estimation",),
    ("simulation",),
    ("analysis", "identification", "__init__.py"),
    ("atlas",),
    ("ros", "plotting"),
    ("cli",),
    ("__main__.py",),
)
LEVEL = {part: i for i, layer in enumerate(LAYERS) for part in layer}

#: (importing module, imported module) -> why this import may run up or across the order
ALLOWED = {
    # MP4 encoding of the rendered MuJoCo frames is matplotlib's (its ffmpeg writer), which only
    # plotting/ imports; render_run imports it inside the function, for an .mp4 target only
    ("atlas/render.py", "atlas_balance.plotting.atlas_plots"): "MP4 encoding is plotting's",
}

#: the extras: imported only inside the functions that need them (ROS: the node modules too)
OPTIONAL = ("mujoco", "cma", "casadi", "dask", "distributed", "matplotlib")
ROS_PACKAGES = ("rclpy", "sensor_msgs", "std_msgs", "rosgraph_msgs", "builtin_interfaces", "lifecycle_msgs",
                "rcl_interfaces", "geometry_msgs", "diagnostic_msgs")
ROS_NODE_MODULES = {"ros/controller_node.py", "ros/sim_node.py", "ros/fastio.py"}


def _own_package(path: Path) -> list[str]:
    """The dotted package ``path`` is in (a package's ``__init__`` is that package)."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return parts[:-1]


def _is_package_module(name: str) -> bool:
    """Whether the absolute dotted ``name`` is a module or package of atlas_balance."""
    rel = Path(*name.split("."))
    return (PACKAGE.parent / rel).is_dir() or (PACKAGE.parent / rel).with_suffix(".py").is_file()


def _import_nodes(tree, local: bool = True):
    """The import statements of ``tree``: all of them, or (``local=False``) those that run when
    the module is imported (not inside a function)."""
    if local:
        yield from (n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)))
        return
    stack = list(tree.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def _imports(path: Path, local: bool = True, source: str | None = None) -> set[str]:
    """Absolute names of the modules ``path`` (or ``source`` as if it were there) imports:
    anywhere in the file, or with ``local=False`` at import time only. ``from pkg import name``
    is ``pkg.name`` when that is a module of the package, else ``pkg``; for outside packages
    both are listed."""
    own = _own_package(path)
    names = set()
    for node in _import_nodes(ast.parse(path.read_text() if source is None else source), local):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
            continue
        base = own[: len(own) - node.level + 1] if node.level else []
        mod = ".".join(base + ([node.module] if node.module else []))
        for a in node.names:
            full = f"{mod}.{a.name}"
            if mod.split(".")[0] != "atlas_balance":
                names.update((mod, full))
            else:
                names.add(full if _is_package_module(full) else mod)
    return names


MODULES = sorted(PACKAGE.rglob("*.py"))


def _part(path: Path) -> str:
    """The folder or top-level module ``path`` belongs to: its entry in LAYERS."""
    return path.relative_to(PACKAGE).parts[0]


def _part_of_name(name: str) -> str:
    """The folder or top-level module of the package an absolute module name is in."""
    parts = name.split(".")
    if len(parts) == 1:
        return "__init__.py"
    return parts[1] if (PACKAGE / parts[1]).is_dir() else f"{parts[1]}.py"


def _rel(path: Path) -> str:
    return path.relative_to(PACKAGE).as_posix()


def _violations(path: Path, source: str | None = None) -> list[str]:
    here = _part(path)
    out = []
    for name in sorted(_imports(path, source=source)):
        if name.split(".")[0] != "atlas_balance":
            continue
        there = _part_of_name(name)
        if there == here or LEVEL[there] < LEVEL[here] or (_rel(path), name) in ALLOWED:
            continue
        out.append(f"{_rel(path)} (layer {LEVEL[here]}: {here}) imports {name} (layer {LEVEL[there]}: {there})")
    return out


# ----------------------------------------------------------------------------- the scan itself


def test_the_scan_sees_imports():
    render = _imports(PACKAGE / "atlas" / "render.py")
    assert "atlas_balance.atlas.model" in render and "numpy" in render
    assert "atlas_balance.plotting.atlas_plots" in render  # inside a function
    assert "matplotlib.pyplot" in _imports(PACKAGE / "plotting" / "_mpl.py")  # inside a function
    assert "matplotlib.pyplot" not in _imports(PACKAGE / "plotting" / "_mpl.py", local=False)
    common = _imports(PACKAGE / "cli" / "common.py")
    assert "atlas_balance.rules" in common  # `from .. import rules`: the module, not the package
    assert "atlas_balance" not in common
    assert "atlas_balance" in _imports(PACKAGE / "cli" / "__init__.py")  # `from .. import __version__`


def test_the_check_finds_imports_up_and_across_the_order():
    """The check can fail: a model module importing the simulation (inside a function), an
    analysis module importing identification (the same layer) and plotting importing the ROS
    nodes are reported; the package's own folder and the layers below are not."""
    probe = PACKAGE / "model" / "probe.py"
    assert _violations(probe, "def f():\n    from ..simulation import simulate\n") == [
        "model/probe.py (layer 3: model) imports atlas_balance.simulation.simulate (layer 6: simulation)"]
    assert _violations(probe, "from . import params\nfrom .. import errors, rules\n") == []
    assert _violations(PACKAGE / "analysis" / "probe.py", "from ..identification import reduce\n")
    assert _violations(PACKAGE / "plotting" / "probe.py", "import atlas_balance.ros.plants\n")
    assert _violations(PACKAGE / "simulation" / "probe.py", "from .. import __version__\n")


# ----------------------------------------------------------------------------- the order


def test_every_folder_and_module_has_a_layer():
    parts = {_part(p) for p in MODULES}
    assert not parts - set(LEVEL), f"place these in LAYERS and docs/architecture.md: {sorted(parts - set(LEVEL))}"


def test_the_doc_states_the_same_order():
    """docs/architecture.md's "Layers" table, row by row, is LAYERS (bottom up)."""
    doc = (ROOT / "docs" / "architecture.md").read_text()
    section = doc.split("## Layers", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if re.match(r"^\|\s*\d+\s*\|", line)]
    layers = []
    for line in rows:
        cells = line.split("|")
        layers.append(tuple(n.rstrip("/") for n in re.findall(r"`([^`]+)`", cells[2])))
    assert tuple(layers) == LAYERS


@pytest.mark.parametrize("path", MODULES, ids=_rel)
def test_imports_point_down_the_layers(path):
    assert not _violations(path)


def test_every_exception_is_still_needed():
    """An ALLOWED entry no import uses any more is removed (the list stays the true exceptions)."""
    used = {(_rel(p), n) for p in MODULES for n in _imports(p)}
    assert not set(ALLOWED) - used, sorted(set(ALLOWED) - used)


# ----------------------------------------------------------------------------- outside packages


@pytest.mark.parametrize("path", [p for p in MODULES if _part(p) != "plotting"], ids=_rel)
def test_only_plotting_imports_matplotlib(path):
    assert not [n for n in _imports(path) if n == "matplotlib" or n.startswith("matplotlib.")]


@pytest.mark.parametrize("path", MODULES, ids=_rel)
def test_only_the_ros_node_modules_import_rclpy_or_ros_messages(path):
    """rclpy and the ROS message packages are the ``ros`` extra: imported by the node modules
    alone (the mapping, validation, watchdog and plants stay plain Python, testable without)."""
    uses = {m for m in _imports(path) if m.split(".")[0] in ROS_PACKAGES}
    if _rel(path) not in ROS_NODE_MODULES:
        assert not uses, f"{_rel(path)} imports {sorted(uses)}"


@pytest.mark.parametrize("path", MODULES, ids=_rel)
def test_optional_dependencies_are_imported_inside_functions(path):
    """Importing any module of the package needs no extra (and leaves matplotlib's backend alone)."""
    at_import = {m for m in _imports(path, local=False) if m.split(".")[0] in OPTIONAL}
    assert not at_import, f"{_rel(path)} imports {sorted(at_import)} when it is imported"
