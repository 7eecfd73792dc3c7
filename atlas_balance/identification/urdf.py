"""A small URDF reader and forward kinematics (numpy only; no MuJoCo needed).

Only what the reduction needs: links with their inertial blocks and collision shapes, joints
with their origins, axes and limits. Frames follow URDF: a joint's ``origin`` is the pose of
the child link frame in the parent link frame at zero angle, the axis is expressed in the
child (joint) frame, and fixed-axis roll-pitch-yaw is R = Rz(yaw) Ry(pitch) Rx(roll).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError


class UrdfError(InputError):
    """A robot description file that is missing, malformed or lacks what is needed."""


def rpy_matrix(rpy) -> np.ndarray:
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def axis_angle_matrix(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


@dataclass
class Collision:
    kind: str  # "box" | "cylinder" | "sphere" | "mesh"
    xyz: np.ndarray
    R: np.ndarray
    size: tuple  # box: (sx, sy, sz); cylinder: (radius, length); sphere: (radius,)


@dataclass
class Link:
    name: str
    mass: float = 0.0
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # about the COM, link axes
    collisions: list = field(default_factory=list)


@dataclass
class Joint:
    name: str
    type: str
    parent: str
    child: str
    xyz: np.ndarray
    R: np.ndarray
    axis: np.ndarray
    lower: float = -math.inf
    upper: float = math.inf
    effort: float = math.inf
    velocity: float = math.inf


def _floats(text, n, what):
    try:
        vals = [float(v) for v in (text or "").split()]
    except ValueError:
        raise UrdfError(f"{what}: {text!r} is not {n} numbers") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise UrdfError(f"{what}: {text!r} is not {n} finite numbers")
    return vals


def _origin(el, what):
    o = el.find("origin") if el is not None else None
    if o is None:
        return np.zeros(3), np.eye(3)
    xyz = _floats(o.get("xyz", "0 0 0"), 3, f"{what} origin xyz")
    rpy = _floats(o.get("rpy", "0 0 0"), 3, f"{what} origin rpy")
    return np.array(xyz), rpy_matrix(rpy)


@dataclass
class RobotModel:
    """Links and joints of a URDF; the root is the one link that is no joint's child."""

    name: str
    links: dict
    joints: dict
    root: str
    source: str = ""
    children: dict = field(default_factory=dict)  # link -> [joint names]
    parent_joint: dict = field(default_factory=dict)  # link -> joint name

    @property
    def total_mass(self) -> float:
        return float(sum(l.mass for l in self.links.values()))

    def joint(self, name: str) -> Joint:
        if name not in self.joints:
            raise UrdfError(f"robot description {self.source!r} has no joint {name!r}")
        return self.joints[name]

    def movable_joints(self) -> list[str]:
        return [n for n, j in self.joints.items() if j.type in ("revolute", "continuous", "prismatic")]

    def subtree_links(self, link: str) -> list[str]:
        out, stack = [], [link]
        while stack:
            l = stack.pop()
            out.append(l)
            stack.extend(self.joints[j].child for j in self.children.get(l, []))
        return out

    def forward_kinematics(self, q: dict | None = None, root_R=None, root_p=None) -> dict:
        """World pose (R, p) of every link frame for joint angles ``q`` (missing: 0)."""
        q = q or {}
        R0 = np.eye(3) if root_R is None else np.asarray(root_R, float)
        p0 = np.zeros(3) if root_p is None else np.asarray(root_p, float)
        poses = {self.root: (R0, p0)}
        stack = [self.root]
        while stack:
            l = stack.pop()
            R, p = poses[l]
            for jn in self.children.get(l, []):
                j = self.joints[jn]
                Rj = R @ j.R
                pj = p + R @ j.xyz
                angle = float(q.get(jn, 0.0))
                if j.type in ("revolute", "continuous") and angle != 0.0:
                    Rc = Rj @ axis_angle_matrix(j.axis, angle)
                    pc = pj
                elif j.type == "prismatic" and angle != 0.0:
                    Rc, pc = Rj, pj + Rj @ (j.axis * angle)
                else:
                    Rc, pc = Rj, pj
                poses[j.child] = (Rc, pc)
                stack.append(j.child)
        return poses


def load_urdf(path: str | Path, required_joints=()) -> RobotModel:
    """Parse a URDF file. Raises :class:`UrdfError` with a one-line reason; ``required_joints``
    as in :func:`parse_urdf`."""
    if not str(path).strip():
        raise UrdfError("URDF path is empty")
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UrdfError(f"URDF file {str(path)!r} does not exist") from None
    except IsADirectoryError:
        raise UrdfError(f"URDF path {str(path)!r} is a folder, not a file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UrdfError(f"cannot read URDF file {str(path)!r}: {getattr(exc, 'strerror', None) or exc}") from None
    return parse_urdf(text, source=str(path), required_joints=required_joints)


def _missing_joint(source: str, name: str, what: str, joints) -> UrdfError:
    # a joint whose name holds the one asked for ('back_bkx_joint'): not merely a close one
    # ('back_bkz' is another joint)
    holding = [j for j in joints if name.lower() in j.lower()]
    return UrdfError(f"URDF file {source!r} has no joint {name!r}" + (f" ({what})" if what else "")
                     + (f"; it has {', '.join(map(repr, holding[:3]))}" if holding else ""))


def parse_urdf(text: str, source: str = "<string>", required_joints=()) -> RobotModel:
    """The :class:`RobotModel` of a URDF text. ``required_joints``: the joints the caller needs,
    names or a mapping {name: what it is}; a missing one is reported by its name (before the
    tree is checked: a missing joint leaves its child link without a parent)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UrdfError(f"URDF file {source!r} is not well-formed XML ({exc})") from None
    if root.tag != "robot":
        raise UrdfError(f"URDF file {source!r}: top element is <{root.tag}>, expected <robot>")
    links: dict[str, Link] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise UrdfError(f"URDF file {source!r}: a <link> has no name")
        link = Link(name)
        inert = el.find("inertial")
        if inert is not None:
            xyz, R = _origin(inert, f"link {name!r} inertial")
            m = inert.find("mass")
            if m is None:
                raise UrdfError(f"URDF file {source!r}: link {name!r} inertial has no <mass>")
            link.mass = _floats(m.get("value"), 1, f"link {name!r} mass")[0]
            if link.mass < 0:
                raise UrdfError(f"URDF file {source!r}: link {name!r} has negative mass {link.mass!r}")
            i = inert.find("inertia")
            if i is None:
                raise UrdfError(f"URDF file {source!r}: link {name!r} inertial has no <inertia>")
            vals = {k: _floats(i.get(k, "0"), 1, f"link {name!r} inertia {k}")[0]
                    for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
            for k in ("ixx", "iyy", "izz"):
                if vals[k] < 0:
                    raise UrdfError(f"URDF file {source!r}: link {name!r} has a negative inertia {k}={vals[k]!r}")
            I = np.array([[vals["ixx"], vals["ixy"], vals["ixz"]],
                          [vals["ixy"], vals["iyy"], vals["iyz"]],
                          [vals["ixz"], vals["iyz"], vals["izz"]]])
            link.com = xyz
            link.inertia = R @ I @ R.T
        for c in el.findall("collision"):
            xyz, R = _origin(c, f"link {name!r} collision")
            g = c.find("geometry")
            if g is None or len(g) == 0:
                continue
            shape = g[0]
            if shape.tag == "box":
                size = tuple(_floats(shape.get("size"), 3, f"link {name!r} box size"))
            elif shape.tag == "cylinder":
                size = (_floats(shape.get("radius"), 1, f"link {name!r} cylinder radius")[0],
                        _floats(shape.get("length"), 1, f"link {name!r} cylinder length")[0])
            elif shape.tag == "sphere":
                size = (_floats(shape.get("radius"), 1, f"link {name!r} sphere radius")[0],)
            else:
                size = ()
            link.collisions.append(Collision(shape.tag, xyz, R, size))
        links[name] = link
    if not links:
        raise UrdfError(f"URDF file {source!r} has no links")
    joints: dict[str, Joint] = {}
    children: dict[str, list] = {}
    parent_joint: dict[str, str] = {}
    for el in root.findall("joint"):
        name, jtype = el.get("name"), el.get("type")
        if not name or not jtype:
            raise UrdfError(f"URDF file {source!r}: a <joint> lacks a name or type")
        p, c = el.find("parent"), el.find("child")
        if p is None or c is None:
            raise UrdfError(f"URDF file {source!r}: joint {name!r} lacks <parent> or <child>")
        parent, child = p.get("link"), c.get("link")
        for l in (parent, child):
            if l not in links:
                raise UrdfError(f"URDF file {source!r}: joint {name!r} refers to unknown link {l!r}")
        if child in parent_joint:
            raise UrdfError(f"URDF file {source!r}: link {child!r} has two parent joints")
        xyz, R = _origin(el, f"joint {name!r}")
        a = el.find("axis")
        axis = np.array(_floats(a.get("xyz"), 3, f"joint {name!r} axis")) if a is not None else np.array([1.0, 0, 0])
        if jtype in ("revolute", "continuous", "prismatic"):
            n = np.linalg.norm(axis)
            if n == 0:
                raise UrdfError(f"URDF file {source!r}: joint {name!r} has a zero axis")
            axis = axis / n
        j = Joint(name, jtype, parent, child, xyz, R, axis)
        lim = el.find("limit")
        if lim is not None:
            for key in ("lower", "upper", "effort", "velocity"):
                if lim.get(key) is not None:
                    setattr(j, key, _floats(lim.get(key), 1, f"joint {name!r} limit {key}")[0])
        joints[name] = j
        children.setdefault(parent, []).append(name)
        parent_joint[child] = name
    needed = required_joints if isinstance(required_joints, dict) else dict.fromkeys(required_joints, "")
    for jn, what in needed.items():
        if jn not in joints:
            raise _missing_joint(source, jn, what, joints)
    roots = [l for l in links if l not in parent_joint]
    if not roots:
        raise UrdfError(f"URDF file {source!r} has no root link: its joints form a loop")
    if len(roots) > 1:
        shown = ", ".join(repr(r) for r in roots[:6]) + (f" and {len(roots) - 6} more" if len(roots) > 6 else "")
        raise UrdfError(f"URDF file {source!r} is not one tree: {len(roots)} links have no parent joint ({shown}); "
                        "a joint attaching all but one of them is missing")
    return RobotModel(root.get("name", ""), links, joints, roots[0], source, children, parent_joint)
