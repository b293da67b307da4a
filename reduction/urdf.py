"""URDF import: links, inertials and joints of a URDF file into a :class:`~redham.reduction.model.MultibodyModel`.

Parser.  The standard library's :mod:`xml.etree.ElementTree`.  Of the PyPI
parsers, ``urdf-parser-py`` (0.0.4, 2021) is the ROS one, unmaintained off
ROS and lenient (it fills missing elements with defaults and warns), and
``yourdfpy`` (0.0.60) drags in ``trimesh[easy]`` and ``lxml`` for meshes we
never read and also defaults a missing ``<mass>`` quietly.  What we read is
five elements (``robot``, ``link/inertial``, ``joint`` with ``origin``,
``axis``, ``parent``, ``child``), and every malformed or physically impossible
input must be refused with a message that names the link or joint, so a
strict reader of our own is shorter than the checks we would wrap around a
lenient one.

Mapping (URDF conventions: a joint's frame is ``origin`` in the parent link's
frame, the child link's frame is the joint frame, ``axis`` is in the joint
frame and defaults to (1, 0, 0); ``rpy`` is roll about X, pitch about Y, yaw
about Z of the fixed frame, R = R_Z(yaw) R_Y(pitch) R_X(roll)):

* ``revolute`` and ``continuous`` become :func:`redham.reduction.joints.revolute`,
  ``prismatic`` :func:`redham.reduction.joints.prismatic`, about / along the
  normalised axis (a zero axis is refused); ``<dynamics>`` (damping,
  friction) is read by nobody: the reference is conservative; ``<limit>``
  only bounds the default excitation's draw (:attr:`UrdfImport.limits`).
  ``floating`` becomes a free joint (chart ``free_chart``) in the joint frame;
  ``planar`` an SE(2) joint in the plane normal to its axis: its joint frame
  is the URDF joint frame turned by the smallest rotation that takes Z onto
  the axis (the child link frame stays the URDF one, ``Body.link_pose``).
  ``<mimic>`` is refused unless ``mimic='independent'``, which keeps each mimic
  joint as a joint of its own (its coupling dropped; :class:`UrdfImport`
  lists each).  A joint whose ``type`` is the name of a
  registered redham joint type (``docs/joint_types.md``) becomes that type in
  the URDF joint frame.
* The tree goes to :func:`redham.reduction.link_tree.assemble`, which
  merges the links ``fixed`` joints join (then judges the merged bodies
  only: a massless frame or a point mass is legal inside a physical body),
  applies the one base rule of every format and sets gravity.  A root link
  named ``world`` is the inertial frame (the ROS and Drake convention; its
  inertial, if any, is ignored): its joints are the file's joints to the
  world, so a ``fixed`` one welds the robot (a fixed base stated by the
  file) and a ``floating`` one gives a free base.  Any other root link has
  no joint: ``base`` (default free) mounts it.
* Coordinates: the base joint's first, then one per movable joint in URDF
  document order (:class:`MultibodyModel` keeps that order whenever the file
  lists parents before children, as URDF writers do; otherwise it is the
  first topological order, see ``model.coordinate_names``).
* Masses: a negative mass is refused anywhere; a link of mass 0 (or without
  ``<inertial>``, which URDF reads as mass 0) is fine when it belongs to a
  physical merged body or to the ground.

Vendor realities, each an opt-in that :func:`import_urdf` records as a change
(:attr:`UrdfImport.changes`, one sentence each), refused with a message that
names the option otherwise:

* ``repair_inertia``: a merged body that is not physical because a link's
  principal inertia violates the triangle inequality (A + B < C) by at most
  :data:`~redham.reduction.link_tree.INERTIA_REPAIR_MAX` of C (CAD exports
  rounded to a few digits land there), or because a link of mass 0 carries an
  inertia (a placeholder some exporters write), is repaired
  (:func:`redham.reduction.link_tree.nearest_valid_inertia`: principal axes
  kept, moments projected onto A + B >= C; a massless link's inertia
  dropped).  A larger violation is no rounding and stays refused.
* ``lenient_xml``: whitespace before the XML declaration, and trailing NUL
  bytes and whitespace after the document (both are read by PyBullet's
  parser) are removed before parsing.
* Drake's convention that a link named ``world`` is the world: a joint whose
  parent ``world`` is not defined hangs from the world, and a root link named
  ``world`` is ground whatever its inertial says (Drake ignores it).  This is
  no change of the robot and is always on.

Gravity (:mod:`.link_tree`): ``gravity=None`` means none on a free base and
(0, 0, -9.81) otherwise (URDF states no gravity).

Every refusal is a ``ValueError`` whose message starts with the source (file
name or ``<string>``) and names the link or joint.
"""
from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import joints as J, lie
from .link_tree import BASE_KINDS, Link, TreeJoint, assemble
from .model import MultibodyModel

#: URDF joint types this importer maps (every type of the URDF specification).
MOVABLE_TYPES = ("revolute", "continuous", "prismatic", "floating", "planar")
URDF_TYPES = MOVABLE_TYPES + ("fixed",)

#: Gravity of a fixed-base model when none is given (m/s^2, world Z up).
DEFAULT_FIXED_BASE_GRAVITY = (0.0, 0.0, -9.81)

_XACRO_NS = "{http://www.ros.org/wiki/xacro}"

#: The name of the world link (ROS and Drake): a root link so named, or an undefined parent so named, is ground.
WORLD_LINK = "world"


@dataclass(frozen=True)
class UrdfLink:
    """A URDF link: its mass, the inertial frame in the link frame and the inertia in that frame."""

    name: str
    mass: float
    inertial_origin: np.ndarray   # 4x4, the inertial (COM) frame in the link frame
    inertia: np.ndarray           # 3x3, about the COM in the inertial frame
    has_inertial: bool


@dataclass(frozen=True)
class UrdfJoint:
    """A URDF joint: type, parent and child link names, origin in the parent link frame, unit axis."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray            # 4x4, joint frame in the parent link frame
    axis: np.ndarray              # unit 3-vector in the joint frame (movable joints)
    limits: tuple[float, float] | None = None     # <limit lower upper> of a revolute or prismatic joint
    mimic: str | None = None      # the joint a <mimic> element couples this one to


@dataclass(frozen=True)
class UrdfRobot:
    name: str
    links: dict[str, UrdfLink]    # in document order
    joints: list[UrdfJoint]       # in document order
    source: str
    changes: tuple[str, ...] = ()  # what a lenient reading removed (lenient_xml)


@dataclass(frozen=True)
class UrdfImport:
    """The model of a URDF file and every change an opt-in made to the file's robot, one sentence each."""

    model: MultibodyModel
    changes: tuple[str, ...]
    limits: dict[str, tuple[float, float]]      # joint name -> (lower, upper) where the file gives them
    base: dict                                  # the base as summary.json states it (link_tree.Assembly.base)


def rpy_to_rotation(rpy) -> np.ndarray:
    """URDF ``rpy``: ``R_Z(yaw) R_Y(pitch) R_X(roll)`` (fixed-axis roll, pitch, yaw)."""
    r, p, y = (float(a) for a in rpy)
    return lie.axis_rotation("Z", y) @ lie.axis_rotation("Y", p) @ lie.axis_rotation("X", r)


# --------------------------------------------------------------------------- parsing

#: a decimal number as XML writes one (xsd:double without INF/NaN)
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?\Z")


def _numbers(text: str | None, n: int, default, where: str, src: str) -> np.ndarray:
    if text is None:
        if default is None:
            raise ValueError(f"{src}: {where} is missing")
        return np.asarray(default, float)
    tokens = text.split()
    if not all(_NUMBER.match(t) for t in tokens):      # float() would also take "1_0" (= 10) or "nan"
        raise ValueError(f"{src}: {where} = {text!r} is not a list of numbers")
    vals = [float(t) for t in tokens]
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{src}: {where} = {text!r} needs {n} finite numbers")
    return np.asarray(vals, float)


def _origin(elem: ET.Element | None, where: str, src: str) -> np.ndarray:
    """The pose of an ``<origin xyz rpy>`` element (identity where absent)."""
    if elem is None:
        return np.eye(4)
    xyz = _numbers(elem.get("xyz"), 3, (0, 0, 0), f"{where} <origin xyz>", src)
    rpy = _numbers(elem.get("rpy"), 3, (0, 0, 0), f"{where} <origin rpy>", src)
    return lie.se3(rpy_to_rotation(rpy), xyz)


def _read_link(el: ET.Element, src: str) -> UrdfLink:
    name = el.get("name")
    inertial = el.find("inertial")
    if inertial is None:
        return UrdfLink(name, 0.0, np.eye(4), np.zeros((3, 3)), False)
    where = f"link {name!r}"
    mass_el = inertial.find("mass")
    if mass_el is None:
        raise ValueError(f"{src}: {where}: <inertial> has no <mass>")
    mass = float(_numbers(mass_el.get("value"), 1, None, f"{where} <mass value>", src)[0])
    if mass < 0:
        raise ValueError(f"{src}: {where} has negative mass {mass:g}")
    inertia_el = inertial.find("inertia")
    if inertia_el is None:
        raise ValueError(f"{src}: {where}: <inertial> has no <inertia>")
    c = {k: float(_numbers(inertia_el.get(k), 1, None, f"{where} <inertia {k}>", src)[0])
         for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    I = np.array([[c["ixx"], c["ixy"], c["ixz"]],
                  [c["ixy"], c["iyy"], c["iyz"]],
                  [c["ixz"], c["iyz"], c["izz"]]])
    return UrdfLink(name, mass, _origin(inertial.find("origin"), where + " <inertial>", src), I, True)


def _read_joint(el: ET.Element, src: str) -> UrdfJoint:
    name = el.get("name")
    where = f"joint {name!r}"
    jtype = el.get("type")
    if jtype is None:
        raise ValueError(f"{src}: {where} has no type")
    if jtype not in URDF_TYPES and jtype.lower() not in J.JOINT_TYPES:
        raise ValueError(f"{src}: {where} has unknown type {jtype!r} (URDF types: {', '.join(URDF_TYPES)}; "
                         f"registered redham joint types: {', '.join(sorted(J.JOINT_TYPES))})")
    mimic_el = el.find("mimic")
    mimic = None if mimic_el is None else (mimic_el.get("joint") or "?")
    links = []
    for tag in ("parent", "child"):
        e = el.find(tag)
        if e is None or not e.get("link"):
            raise ValueError(f"{src}: {where} has no <{tag} link=...>")
        links.append(e.get("link"))
    axis_el = el.find("axis")
    axis = _numbers(None if axis_el is None else axis_el.get("xyz"), 3, (1, 0, 0), f"{where} <axis xyz>", src)
    n = float(np.linalg.norm(axis))
    if jtype in ("revolute", "continuous", "prismatic", "planar"):
        if n < 1e-12:
            raise ValueError(f"{src}: {where} has a zero axis {axis.tolist()}")
        axis = axis / n
    return UrdfJoint(name, jtype, links[0], links[1], _origin(el.find("origin"), where, src), axis,
                     _limits(el.find("limit") if jtype in ("revolute", "prismatic") else None), mimic)


def _limits(el: ET.Element | None) -> tuple[float, float] | None:
    """``(lower, upper)`` of a ``<limit>``, or None where absent, empty (lower >= upper, as some files write
    0 0) or not numbers: limits only bound the default excitation's draw, never the dynamics, so an
    unreadable one is not a reason to refuse a file."""
    if el is None:
        return None
    try:
        lo, hi = (float(_numbers(el.get(k), 1, None, k, "")[0]) for k in ("lower", "upper"))
    except ValueError:
        return None
    return (lo, hi) if lo < hi else None


def _trailing_nuls(text: bytes | str) -> int:
    """How many NUL bytes the end of ``text`` holds, among trailing whitespace."""
    nul, ws = ("\0", " \t\r\n") if isinstance(text, str) else (b"\0", b" \t\r\n")
    tail = text[len(text.rstrip(nul + ws)):]
    return tail.count(nul)


def _lenient(text: bytes | str, src: str) -> tuple[bytes | str, list[str]]:
    """``text`` without whitespace before its XML declaration and NUL bytes or whitespace after it, and
    what was removed (``lenient_xml``)."""
    nul, ws = ("\0", " \t\r\n") if isinstance(text, str) else (b"\0", b" \t\r\n")
    changes = []
    head = text.lstrip(ws)
    if len(head) < len(text):
        changes.append(f"{src}: removed {len(text) - len(head)} whitespace character(s) before the document")
    n_nul = _trailing_nuls(head)
    if n_nul:
        head = head.rstrip(nul + ws)
        changes.append(f"{src}: removed {n_nul} NUL byte(s) at the end of the file")
    return head, changes


def _parse_problem(text: bytes | str, src: str, error: ET.ParseError) -> str:
    """What to fix in a document the parser refused, where it is one PyBullet reads (``lenient_xml``)."""
    ws, decl = (" \t\r\n", "<?xml") if isinstance(text, str) else (b" \t\r\n", b"<?xml")
    lead = len(text) - len(text.lstrip(ws))
    if lead and text.lstrip(ws).startswith(decl):
        return (f"{src}: the XML declaration is not at the start of the file ({lead} whitespace character(s) "
                f"before it): delete them, or pass --lenient-xml to read the file without them")
    if _trailing_nuls(text):
        return (f"{src}: the file ends in {_trailing_nuls(text)} NUL byte(s) after the document, which is not "
                f"XML: delete them, or pass --lenient-xml to read the file without them")
    return f"{src}: not well-formed XML ({error})"


def read_urdf(path_or_string, lenient_xml: bool = False) -> UrdfRobot:
    """Parse a URDF file (path) or document (a string starting with ``<``) without interpreting it.

    ``lenient_xml`` removes whitespace before the document and NUL bytes after it first (module
    docstring); the robot's ``changes`` say what was removed."""
    if isinstance(path_or_string, (str, os.PathLike)) and not str(path_or_string).lstrip().startswith("<"):
        path = Path(path_or_string)
        src = path.name
        try:
            text = path.read_bytes()       # the parser honours the document's encoding (UTF-16, Latin-1, ...)
        except OSError as e:
            raise ValueError(f"{src}: cannot read URDF: {e.strerror}") from None
    else:
        src, text = "<string>", str(path_or_string)
    changes: list[str] = []
    if lenient_xml:
        text, changes = _lenient(text, src)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise ValueError(_parse_problem(text, src, e)) from None
    if root.tag != "robot":
        raise ValueError(f"{src}: the root element is <{root.tag}>, not <robot>")
    if any(isinstance(e.tag, str) and e.tag.startswith(_XACRO_NS) for e in root.iter()):
        raise ValueError(f"{src}: contains xacro macros; expand it with xacro first")
    links: dict[str, UrdfLink] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise ValueError(f"{src}: a <link> has no name")
        if name in links:
            raise ValueError(f"{src}: link {name!r} is defined twice")
        links[name] = _read_link(el, src)
    joints: list[UrdfJoint] = []
    for el in root.findall("joint"):
        if not el.get("name"):
            raise ValueError(f"{src}: a <joint> has no name")
        j = _read_joint(el, src)
        if any(k.name == j.name for k in joints):
            raise ValueError(f"{src}: joint {j.name!r} is defined twice")
        joints.append(j)
    if not links:
        raise ValueError(f"{src}: no <link> elements")
    if any(j.parent == WORLD_LINK for j in joints) and WORLD_LINK not in links:
        links = {WORLD_LINK: UrdfLink(WORLD_LINK, 0.0, np.eye(4), np.zeros((3, 3)), False), **links}
    return UrdfRobot(root.get("name") or "robot", links, joints, src, tuple(changes))


# --------------------------------------------------------------------------- topology

def _tree(robot: UrdfRobot) -> tuple[str, list[UrdfJoint]]:
    """The root link and the joints in depth-first order from it; refuses anything but one tree."""
    src = robot.source
    parent_joint: dict[str, UrdfJoint] = {}
    for j in robot.joints:
        for role, link in (("parent", j.parent), ("child", j.child)):
            if link not in robot.links:
                raise ValueError(f"{src}: joint {j.name!r}: {role} link {link!r} is not defined")
        if j.parent == j.child:
            raise ValueError(f"{src}: joint {j.name!r} connects link {j.child!r} to itself (a cycle)")
        if j.child in parent_joint:
            raise ValueError(f"{src}: link {j.child!r} has two parents (joints {parent_joint[j.child].name!r} "
                             f"and {j.name!r}): URDF describes a tree")
        parent_joint[j.child] = j
    roots = [n for n in robot.links if n not in parent_joint]
    if not roots:
        raise ValueError(f"{src}: every link has a parent, so the joints form a cycle")
    if len(roots) > 1:
        raise ValueError(f"{src}: several root links {roots}: the links are not connected into one tree")
    children: dict[str, list[UrdfJoint]] = {n: [] for n in robot.links}
    for j in robot.joints:
        children[j.parent].append(j)
    order, stack, seen = [], [roots[0]], {roots[0]}
    while stack:
        link = stack.pop()
        for j in reversed(children[link]):
            order.append(j)
            seen.add(j.child)
            stack.append(j.child)
    unreached = [n for n in robot.links if n not in seen]
    if unreached:
        raise ValueError(f"{src}: links {unreached} are not reachable from the root link {roots[0]!r}: "
                         f"their joints form a cycle")
    return roots[0], order


MIMIC_MODES = ("refuse", "independent")


def load_urdf(path_or_string, base: str | None = None, gravity=None, free_chart: str = "YXZ") -> MultibodyModel:
    """A :class:`MultibodyModel` of a URDF (file path or XML string); see the module docstring.

    ``base`` is ``'free'``, ``'fixed'`` or ``'planar'`` (:mod:`.link_tree`'s base rule; None: the file's, else
    free).  Raises ``ValueError`` naming the problem for any input the reference cannot use.
    """
    return import_urdf(path_or_string, base, gravity, free_chart).model


def _mimic_problems(robot: UrdfRobot, mimic: str, changes: list[str]) -> list[str]:
    coupled = [j for j in robot.joints if j.mimic is not None and j.type != "fixed"]
    if not coupled:
        return []
    by_name = {j.name: j for j in robot.joints}
    broken = []
    for j in coupled:                   # a coupling that names no coordinate is a broken file, in either mode
        target = by_name.get(j.mimic)
        if target is None or target.type == "fixed" or j.mimic == j.name:
            why = ("itself" if j.mimic == j.name else f"joint {j.mimic!r}, which " +
                   ("does not exist" if target is None else "is fixed"))
            broken.append(f"joint {j.name!r}: <mimic> couples it to {why}: fix the file")
            continue
        seen = [j.name]
        while target is not None and target.mimic is not None and target.type != "fixed":
            if target.name in seen:
                broken.append(f"joint {j.name!r}: <mimic> couplings form a cycle "
                              f"({' -> '.join(seen[seen.index(target.name):] + [target.name])}): fix the file")
                break
            seen.append(target.name)
            target = by_name.get(target.mimic)
    if broken:
        return broken
    if mimic != "independent":
        j = coupled[0]
        return [f"joint {j.name!r}: <mimic> couples it to joint {j.mimic!r} ({len(coupled)} mimic joint(s) in "
                f"the file), which the reference does not support; --mimic-independent treats each mimic joint as "
                f"an independent joint (the robot then has {len(coupled)} more d.o.f. than the vendor's, and the "
                f"coupling is not checked)"]
    for j in coupled:
        changes.append(f"joint {j.name!r}: <mimic joint={j.mimic!r}> dropped; it moves as an independent joint "
                       f"(one more d.o.f.; the coupling is not simulated)")
    return []


def import_urdf(path_or_string, base: str | None = None, gravity=None, free_chart: str = "YXZ",
                repair_inertia: bool = False, mimic: str = "refuse", lenient_xml: bool = False) -> UrdfImport:
    """:func:`load_urdf` with the vendor-reality opt-ins of the module docstring; returns the model, the
    changes they made (one sentence each), the joints' limits and the base (:class:`.link_tree.Assembly`)."""
    if base is not None and base not in BASE_KINDS:
        raise ValueError(f"base must be 'free', 'fixed' or 'planar', got {base!r}")
    if mimic not in MIMIC_MODES:
        raise ValueError(f"mimic must be one of {', '.join(MIMIC_MODES)}, got {mimic!r}")
    robot = read_urdf(path_or_string, lenient_xml=lenient_xml)
    changes = list(robot.changes)
    problems = _mimic_problems(robot, mimic, changes)
    root, order = _tree(robot)
    world = {root: np.eye(4)}                      # link frames at q = 0, root link at the world identity
    for j in order:
        world[j.child] = world[j.parent] @ j.origin
    ground = root if root == WORLD_LINK else None  # a root named world is the inertial frame (its inertial ignored)
    links = [Link(n, robot.links[n].mass, world[n] @ robot.links[n].inertial_origin, robot.links[n].inertia,
                  world[n]) for n in [root] + [j.child for j in robot.joints] if n != ground]
    joints = []
    for j in robot.joints:
        pose = world[j.child]
        if j.type == "planar":
            pose = pose @ lie.se3(R=_rotation_z_onto(j.axis))
        joints.append(TreeJoint(j.name, J.fixed() if j.type == "fixed" else _joint_type(j, free_chart),
                                None if j.parent == ground else j.parent, j.child, pose))
    got = assemble(links, joints, robot.source, robot.name, base=base, gravity=gravity,
                   file_gravity=DEFAULT_FIXED_BASE_GRAVITY,
                   file_gravity_from="redham's default for a grounded robot (URDF states no gravity)",
                   free_chart=free_chart, repair_inertia=repair_inertia, refusals=problems)
    limits = {j.name: j.limits for j in robot.joints if j.type != "fixed" and j.limits is not None}
    return UrdfImport(got.model, tuple(changes) + got.changes, limits, got.base)


def _joint_type(j: UrdfJoint, free_chart: str) -> J.JointType:
    if j.type not in URDF_TYPES:                 # a registered redham type (docs/joint_types.md)
        return J.joint_type(j.type)
    if j.type == "prismatic":
        return J.prismatic(j.axis)
    if j.type == "floating":
        return J.free(free_chart)
    if j.type == "planar":
        return J.planar()
    return J.revolute(j.axis)


def _rotation_z_onto(a: np.ndarray) -> np.ndarray:
    """The smallest rotation taking Z onto the unit vector ``a`` (a half turn about X for a = -Z)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ a)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    w = np.cross(z, a)
    return np.eye(3) + lie.hat3(w) + lie.hat3(w) @ lie.hat3(w) / (1 + c)
