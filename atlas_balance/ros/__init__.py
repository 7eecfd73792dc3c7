"""The balance controller as a ROS 2 node, and the simulators as ROS 2 nodes (docs/ros2.md).

rclpy is imported only inside this subpackage's node modules (``controller_node``,
``sim_node``), never at import time of this module: :mod:`.logic` (validation, pairing,
watchdog: everything the nodes decide) and the joint mapping it uses
(:mod:`atlas_balance.identification.mapping`) are plain Python.

The ROS 2 Python wheels (the ``ros`` extra) keep their shared libraries in
``site-packages/ros_*.libs`` and ``<prefix>/lib``, which the dynamic loader must be told about
before the process starts (LD_LIBRARY_PATH is read once, at exec). The ``ros-wheels-bootstrapper``
wheel does it from a ``.pth`` file by re-executing every Python process of the environment;
:func:`ensure_ros_environment` does the same for ``atlas-balance ros`` alone, so the command works
also where that ``.pth`` does not run (``python -S``, an interpreter whose ``sys.prefix`` is not
the wheels' prefix, a guard variable inherited from a parent with another environment).
"""

from __future__ import annotations

import glob
import importlib.util
import os
import sys
from pathlib import Path

from ..errors import InputError

INSTALL_LINE = "pip install 'atlas-balance[ros]'"
#: set in the environment of the re-executed process: a second pass never re-executes again
REEXEC_MARK = "ATLAS_BALANCE_ROS_REEXEC"


class RosMissingError(InputError):
    """The ROS 2 wheels are not installed (or their libraries cannot be found)."""


def find_rclpy() -> Path | None:
    """The folder holding the ``rclpy`` package (its site-packages), without importing it."""
    try:
        spec = importlib.util.find_spec("rclpy")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin:
        return None
    return Path(spec.origin).resolve().parent.parent


def library_dirs(site: Path) -> list[str]:
    """The folders of the wheels' shared libraries: ``site/ros_*.libs`` and ``<prefix>/lib``
    of the prefix that holds ``site`` (``<prefix>/lib/pythonX.Y/site-packages``) and of
    ``sys.prefix``."""
    dirs = sorted(str(Path(p).resolve()) for p in glob.glob(str(site / "ros_*.libs")) if Path(p).is_dir())
    for prefix in (site.parent.parent.parent, Path(sys.prefix)):
        lib = prefix / "lib"
        if lib.is_dir() and str(lib.resolve()) not in dirs:
            dirs.append(str(lib.resolve()))
    return dirs


def missing_library_dirs(site: Path, env=None) -> list[str]:
    env = os.environ if env is None else env
    have = {str(Path(p).resolve()) for p in env.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p}
    return [d for d in library_dirs(site) if d not in have]


def ros_environment(site: Path, env=None) -> dict:
    """A copy of ``env`` whose LD_LIBRARY_PATH has the wheels' library folders first."""
    env = dict(os.environ if env is None else env)
    old = [p for p in env.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p]
    env["LD_LIBRARY_PATH"] = os.pathsep.join(library_dirs(site) + old)
    env["_ROS_WHEELS_BOOTSTRAP_COMPLETE"] = "1"  # the bootstrapper's .pth: nothing more to do
    return env


def _is_our_process() -> bool:
    argv = getattr(sys, "orig_argv", sys.argv)
    return any(a.endswith("atlas-balance") or a == "atlas_balance" or a.endswith("atlas_balance/__main__.py")
               for a in argv)


#: Fast DDS's transports for the package's nodes unless the environment names its own: UDPv4 only.
#: With shared memory (Fast DDS's default between processes of one machine) a subscriber that
#: dies without a goodbye holds the sending thread on its port's health check, and every other
#: subscriber gets the commands late, in a burst; on loopback UDP the latency of these small
#: messages is the same (benchmarks/bench_ros_kills.py, benchmarks/README.md)
DDS_TRANSPORTS = ("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")


def dds_defaults(env=None) -> dict:
    """``env`` (default os.environ, changed in place) with :data:`DDS_TRANSPORTS` unless it sets
    the variable itself."""
    env = os.environ if env is None else env
    env.setdefault(*DDS_TRANSPORTS)
    return env


def ensure_ros_environment() -> None:
    """Raise RosMissingError (exit 2, the install line) without the wheels; set the package's
    DDS defaults (:func:`dds_defaults`); when the library path lacks their folders, re-execute
    this ``atlas-balance`` process with it set (a library caller gets the variable to set
    instead)."""
    site = find_rclpy()
    if site is None:
        raise RosMissingError(f"this needs the ROS 2 Python wheels (rclpy): install them with {INSTALL_LINE}")
    dds_defaults()
    missing = missing_library_dirs(site)
    if not missing:
        return
    if os.environ.get(REEXEC_MARK) or not _is_our_process():
        raise RosMissingError(
            f"the ROS 2 wheels' libraries are not on the library path: start the process with "
            f"LD_LIBRARY_PATH={os.pathsep.join(library_dirs(site))}")
    env = ros_environment(site)
    env[REEXEC_MARK] = "1"
    sys.stdout.flush()
    sys.stderr.flush()
    argv = list(getattr(sys, "orig_argv", [sys.executable] + sys.argv))
    os.execve(sys.executable, [sys.executable] + argv[1:], env)


def isolated_environment(domain_id: int, env=None) -> dict:
    """The environment of a node process on its own ROS domain, discovery on this machine only
    (and the wheels' library path, so the child needs no re-execution)."""
    site = find_rclpy()
    env = ros_environment(site, env) if site is not None else dict(os.environ if env is None else env)
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env
