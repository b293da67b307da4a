"""SDF import through Drake's parser (``pydrake.multibody.parsing.Parser``), into a reference model.

Drake parses the file into a ``MultibodyPlant`` (no ``SceneGraph``, so no
geometry is loaded: meshes and collision shapes are ignored), resolving
everything SDFormat defines as Drake does: ``<pose relative_to=...>``,
``<xyz expressed_in=...>``, nested models and frames, ``<include>`` with
``package://`` and ``model://`` URIs (through the package map, populated
from the ``package.xml`` files above the file and, for the packages the file names, ``ROS_PACKAGE_PATH``).
The importer then reads the finalized plant at q = 0:

* each link's pose ``X_WB``, mass, COM ``p_BoBcm`` and rotational inertia
  about the COM in the link frame (Drake's ``SpatialInertia``);
* each joint's frame on the child ``M`` in the world (at q = 0 it coincides
  with the frame on the parent ``F``) and its type: ``revolute`` (and
  ``continuous``) about the axis in F, ``prismatic`` along it, ``fixed``
  (Drake's weld), ``ball`` (Drake's BallRpyJoint) a ``spherical`` joint,
  ``universal`` a ``universal`` joint about F's x then y (Drake's
  ``R_x(q0) R_y(q1)``), ``screw`` redham's ``helical`` joint (axis and pitch
  read off Drake's joint at q = 1 rad, so they are Drake's however the file
  spells them), Drake's ``planar`` a ``planar`` joint;
* a link without a joint (Drake gives it a floating joint) is the robot's
  base, mounted as ``--base`` says (:mod:`redham.reduction.link_tree`).

Coordinates: one per joint coordinate in Drake's order for revolute,
prismatic, screw, universal and planar joints (Drake's q); ball joints use
redham's Euler chart R_X R_Y R_Z.

What the conservative reference does not have: joint damping, springs, joint
limits, actuators (Drake actuates every joint whose ``<effort>`` is not 0;
noted where the file speaks of effort), reflected rotor inertia and collision
geometry are removed with a note each; constraints (Drake's coupler,
distance, ball and weld constraints, SDF gearbox joints) and ``<mimic>`` are
refused.  What Drake would change without a word is refused or stated
(:func:`survey`, docs/design.md §5.3): an inertia Drake finds invalid (it
puts its default, mass 1, in its place) and an include of an MJCF file or of
a file of no robot format are refused; SDFormat's default inertial, where a link gives none, is
noted.  :func:`survey` also lists the files Drake reads, checked regular.  Gravity: the plant's (Drake's default
0 0 -9.81) for a grounded robot, none on a free base unless ``--gravity``.

Every refusal is a ``ValueError`` whose message starts with ``<file> (SDF):``.
Drake is imported when a file is loaded, as the adapters import their engines.
"""
from __future__ import annotations

import contextlib
import importlib.metadata
import logging
import os
import re
from pathlib import Path

import numpy as np

from redham.reduction import joints as J, lie
from redham.reduction.link_tree import Assembly, Link, TreeJoint, assemble

from .provenance import regular_file, xml_root
from .stripped import STRIPPED, amount, plural, removed

FORMAT = "SDF"

REFUSED = {"constraints": "constraints couple or close chains; the reference is an open chain"}

_INVALID_INERTIA = re.compile(r"A link named (\S+) has invalid inertia")


def _one_line(err: Exception) -> str:
    """Drake's diagnostics (one ``error: ...`` line each) as one line."""
    lines = (line.strip() for line in str(err).splitlines())
    return "; ".join(line[len("error: "):] if line.startswith("error: ") else line for line in lines if line)


def parse_sdf(path):
    """Drake's finalized plant of the file, the number of joints the file declares (Drake's joints
    0 .. n-1; Finalize adds the floating ones after them) and Drake's parser warnings."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    src = f"{Path(path).name} ({FORMAT})"
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    with _drake_warnings() as warnings:
        try:
            _add_packages(parser.package_map(), Path(path))
            parser.AddModels(str(path))
            declared = plant.num_joints()
            plant.Finalize()
        except Exception as e:            # Drake raises RuntimeError (and others) with its own diagnostics
            raise ValueError(f"{src}: Drake {_drake_version()} does not parse it: {_one_line(e)}") from None
    return plant, declared, warnings


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


@contextlib.contextmanager
def _drake_warnings():
    """Drake's parser warnings (sent to Python's ``drake`` logger) collected instead of printed: they become
    import notes, so the terminal shows them once, in the notes, and a refusal stays one line."""
    logger, handler = logging.getLogger("drake"), _Collect()
    propagate = logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield handler.messages
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate


def _add_packages(packages, path: Path) -> None:
    """``package://`` and ``model://`` roots: the ``package.xml`` files in the file's folder and above it
    (a ROS package layout), then, for each package the file names that is still unknown, the folders of
    ``ROS_PACKAGE_PATH``, searched for that package only (:func:`_find_packages`)."""
    for folder in path.resolve().parents:
        manifest = folder / "package.xml"
        if manifest.is_file():
            try:
                packages.AddPackageXml(str(manifest))
            except Exception:         # a package of that name is already known (the nearer one wins)
                pass
    named = set(re.findall(r"(?:package|model)://([^/\s<>\"']+)", path.read_text(errors="replace")))
    _find_packages({n for n in named if not packages.Contains(n)}, packages)


#: pseudo file systems, never searched for packages: Drake's own crawl of ROS_PACKAGE_PATH=/ walks /proc's
#: self-referencing links and fails every file with "Too many levels of symbolic links"
_PSEUDO_FOLDERS = ("/proc", "/sys", "/dev")


def _find_packages(wanted: set[str], packages) -> None:
    """Add the packages ``wanted`` from the folders of ``ROS_PACKAGE_PATH`` (first found wins, as in ROS),
    walking each folder without following symbolic links, not into a package (ROS packages do not nest) nor
    a pseudo file system, and stopping when every wanted package is found."""
    for root in filter(None, os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)):
        for folder, dirs, files in os.walk(root):          # unreadable folders are skipped (onerror None)
            if "package.xml" in files:
                dirs[:] = []
                manifest = xml_root(Path(folder) / "package.xml")
                name = "" if manifest is None else (manifest.findtext("name") or "").strip()
                if name in wanted:
                    packages.Add(name, folder)
                    wanted.discard(name)
                    if not wanted:
                        return
            dirs[:] = [d for d in dirs if os.path.join(folder, d) not in _PSEUDO_FOLDERS]


#: SDFormat's inertial values where the file gives none (no ``<inertial>``, or one without them)
SDF_DEFAULT = {"mass": "mass 1 kg", "inertia": "ixx = iyy = izz = 1 kg m^2, no products"}


def _include_target(uri: str, packages, src: str) -> list[Path]:
    """The files Drake reads for an ``<include><uri>`` (a model folder's model.config, then the model file);
    none where it does not resolve.  ``file://``,
    ``package://`` and ``model://`` go through the package map; SDFormat looks a plain path up in the working
    directory, then in ``SDF_PATH`` (not in the including file's folder: measured with Drake 1.51)."""
    if "://" in uri and not uri.startswith(("file://", "package://", "model://")):
        return []
    if "://" in uri:
        try:
            target = Path(packages.ResolveUrl(uri))
        except Exception:                # an unknown package: Drake's own parse gives the diagnosis
            return []
    else:
        folders = [Path.cwd(), *(Path(d) for d in os.environ.get("SDF_PATH", "").split(os.pathsep) if d)]
        target = next((d / uri for d in folders if os.path.exists(d / uri)), None)
        if target is None:
            return []
    if not target.is_dir():
        return [target] if os.path.exists(target) else []
    config = target / "model.config"     # a model folder: its model.config names the model file, else model.sdf
    found = [regular_file(config, f"{src}: model file")] if os.path.exists(config) else []
    entries = [] if not found or (root := xml_root(config)) is None else root.findall("sdf")
    best = max(entries, key=lambda e: tuple(int(x) for x in re.findall(r"\d+", e.get("version", "0"))),
               default=None)
    target = target / (best.text.strip() if best is not None and best.text else "model.sdf")
    return found + [target] if os.path.exists(target) else []


def survey(path) -> tuple[list[Path], list[str]]:
    """The files Drake reads to parse the file (it and its ``<include>`` targets, recursively; no geometry
    is loaded), each checked a regular file before Drake opens it (:mod:`.provenance`), and the notes on what
    the file leaves to SDFormat's defaults.  Refused: an include that is not an SDF, URDF or MJCF file (Drake
    would drop it without a word), an MJCF include (Drake's MJCF reader is not MuJoCo's compiler, whose reading
    redham takes for MJCF, and Drake 1.51 aborts the process on some), and ``<mimic>`` (Drake's continuous plant ignores the coupling, so the
    joints would move independently)."""
    from pydrake.multibody.parsing import PackageMap
    main = Path(path)
    src = f"{main.name} ({FORMAT})"
    packages = PackageMap()
    _add_packages(packages, main)
    files, todo, defaults = [main], [main], {}
    while todo:
        f = todo.pop(0)
        root = xml_root(f)
        if root is None or root.tag != "sdf":            # a URDF include: Drake's URDF reader (no includes)
            continue
        for joint in root.iter("joint"):
            mimic = next((m for m in joint.iter() if m.tag.rsplit("}", 1)[-1] in ("mimic", "drake_mimic")), None)
            if mimic is not None:
                raise ValueError(f"{src}: joint {joint.get('name')!r}: <mimic> couples it to joint "
                                 f"{mimic.get('joint')!r}, which the reference does not support (and Drake's "
                                 f"continuous plant drops); remove the <mimic> to validate independent joints")
        for link in root.iter("link"):
            inertial = link.find("inertial")
            if inertial is not None and inertial.get("auto", "false").strip().lower() in ("true", "1"):
                continue                 # SDFormat computes it from the collision geometry
            lacks = tuple(t for t in ("mass", "inertia") if inertial is None or inertial.find(t) is None)
            if lacks:
                defaults.setdefault(lacks, []).append(link.get("name") or "?")
        for inc in root.iter("include"):
            uri = (inc.findtext("uri") or "").strip()
            found = _include_target(uri, packages, src) if uri else []
            if not found or found[-1].resolve() in {g.resolve() for g in files}:
                continue
            *config, target = found
            files.extend(config)
            regular_file(target, f"{src}: included file")
            kind = getattr(xml_root(target), "tag", None)
            if kind == "mujoco":
                raise ValueError(f"{src}: <include> {uri!r} ({target}) is an MJCF file, which Drake would read with "
                                 f"its own MJCF parser, not MuJoCo's compiler (redham's reading of MJCF; Drake "
                                 f"{_drake_version()} also aborts on some): validate the MJCF file by itself")
            if kind not in ("sdf", "robot"):
                what = f"its root element is <{kind}>" if kind else "it is not well-formed XML"
                raise ValueError(f"{src}: <include> {uri!r} ({target}) is not an SDF, URDF or MJCF file ({what}); "
                                 f"Drake would drop it without a word")
            files.append(target)
            todo.append(target)
    parts = [f"{' and '.join(SDF_DEFAULT[t] for t in lacks)} for {plural(len(names), 'link')} without "
             f"{'<inertial>' if len(lacks) == 2 else f'<{lacks[0]}>'} ({', '.join(map(repr, names))})"
             for lacks, names in sorted(defaults.items())]
    return files, [f"SDFormat's defaults stand in where the file gives none: {'; '.join(parts)}"] if parts else []


def _drake_version() -> str:
    try:
        return importlib.metadata.version("drake")
    except importlib.metadata.PackageNotFoundError:
        return "(version unknown)"


def _pose(X) -> np.ndarray:
    return np.asarray(X.GetAsMatrix4(), float)


def _joint_type(plant, joint, ctx, src: str) -> J.JointType:
    kind = joint.type_name()
    if kind == "weld":
        return J.fixed()
    if kind == "revolute":
        return J.revolute(np.asarray(joint.revolute_axis(), float))
    if kind == "prismatic":
        return J.prismatic(np.asarray(joint.translation_axis(), float))
    if kind == "ball_rpy":
        return J.spherical("XYZ")
    if kind == "universal":
        return J.universal((1, 0, 0), (0, 1, 0))
    if kind == "planar":
        return J.planar()
    if kind == "screw":
        return _screw(plant, joint, ctx)
    raise ValueError(f"{src}: joint {joint.name()!r} is a Drake {kind} joint, which redham does not map")


def _screw(plant, joint, ctx) -> J.JointType:
    """Drake's screw joint as redham's helical joint: its motion at q = 1 rad read off the plant."""
    probe = plant.CreateDefaultContext()
    q = plant.GetPositions(ctx)
    q[joint.position_start()] = 1.0
    plant.SetPositions(probe, q)
    X_FM = _pose(joint.frame_on_child().CalcPose(probe, joint.frame_on_parent()))
    axis = lie.so3_log(X_FM[:3, :3])                      # a rotation of 1 rad: the unit axis itself
    return J.helical(axis, pitch=float(axis @ X_FM[:3, 3]))


def stripped_features(plant, declared_joints: list, path) -> list[str]:
    notes = []
    damped = [float(d) for j in declared_joints for d in j.default_damping_vector() if d != 0]
    if damped:
        notes.append(removed(f"damping {amount(damped)} on {plural(len(damped), 'joint coordinate')}", "damping"))
    springs = plant.num_force_elements() - 1             # force element 0 is the gravity field
    if springs:
        notes.append(removed(plural(springs, "spring"), "springs"))
    limited = [j for j in declared_joints if j.num_positions() and
               (np.isfinite(j.position_lower_limits()).any() or np.isfinite(j.position_upper_limits()).any())]
    if limited:
        notes.append(removed(f"limits on {plural(len(limited), 'joint')}", "limits"))
    # Drake actuates every joint whose <effort> is not 0.  In a file that names no <effort> (nor Drake's
    # actuator tags) those actuators are Drake's default, not the file's, and go without a note
    text = Path(path).read_text(encoding="utf-8", errors="replace")
    actuators = [plant.get_joint_actuator(k) for k in plant.GetJointActuatorIndices()]
    if actuators and any(tag in text for tag in ("<effort", "controller_gains", "rotor_inertia", "gear_ratio")):
        notes.append(removed(f"{plural(len(actuators), 'actuator')} (Drake actuates each joint whose <effort> "
                             f"is not 0)", "actuators"))
    reflected = [a.default_rotor_inertia() * a.default_gear_ratio() ** 2 for a in actuators]
    if any(reflected):                   # Drake adds it to the mass matrix
        hit = [r for r in reflected if r]
        notes.append(removed(f"reflected rotor inertia {amount(hit)} on {plural(len(hit), 'joint')}", "armature"))
    if "<collision" in text:
        notes.append(f"collision geometry ignored: {STRIPPED['contacts']}")
    return notes


def load_sdf(path, base: str | None = None, gravity=None,
             repair_inertia: bool = False) -> tuple[Assembly, list[str], dict[str, tuple[float, float]]]:
    """The reference model of an SDF file (with its base, :class:`~redham.reduction.link_tree.Assembly`), the
    notes on what was stripped (module docstring), and the file's position limits of its one-coordinate
    joints (joint name -> (lower, upper), Drake's coordinate, which is redham's), which bound the default
    excitation only, as a URDF's do."""
    from pydrake.multibody.tree import BodyIndex, JointIndex
    src = f"{Path(path).name} ({FORMAT})"
    plant, declared, warnings = parse_sdf(path)
    invalid = [w for w in warnings if _INVALID_INERTIA.search(w)]
    if invalid:                       # Drake puts its default inertia in the place of each: refuse, as URDF does
        names = [_INVALID_INERTIA.search(w).group(1) for w in invalid]
        detail = next((" ".join(w.split(": warning: ")[-1].split()) for w in warnings
                       if "inertia" in w and w not in invalid), "")
        detail = re.sub(r"Failure at \S+ in \w+\(\): ", "", detail)
        raise ValueError(f"{src}: link{'s' if len(names) > 1 else ''} {', '.join(map(repr, names))}: invalid "
                         f"<inertial> (negative, zero or NaN mass, negative moments or moments violating the "
                         f"triangle inequality), which Drake would replace by its default inertia (mass 1 kg)"
                         + (f"; Drake: {detail}" if detail else ""))
    if plant.num_constraints():
        raise ValueError(f"{src}: {plant.num_constraints()} constraint(s) (couplers, gearbox joints or Drake "
                         f"constraints): {REFUSED['constraints']}")
    joints = [plant.get_joint(JointIndex(k)) for k in range(declared)]
    ctx = plant.CreateDefaultContext()
    q = plant.GetPositions(ctx)
    for j in joints:
        q[j.position_start():j.position_start() + j.num_positions()] = 0.0
    plant.SetPositions(ctx, q)
    world = plant.world_body().index()
    bodies = [plant.get_body(BodyIndex(k)) for k in range(plant.num_bodies()) if k != world]
    short = [b.name() for b in bodies]
    unique = len(set(short)) == len(short)              # nested models may reuse a link name: scope it then
    name_of = {b.index(): (b.name() if unique else b.scoped_name().get_full()) for b in bodies}
    links, tree = [], []
    for body in bodies:
        name = name_of[body.index()]
        X_WB = _pose(plant.EvalBodyPoseInWorld(ctx, body))
        M = body.default_spatial_inertia()
        com = np.asarray(M.get_com(), float)
        inertia = np.asarray(M.Shift(com).CalcRotationalInertia().CopyToFullMatrix3(), float)
        links.append(Link(name, float(body.default_mass()), X_WB @ lie.se3(p=com), inertia, X_WB))
    for j in joints:
        parent = None if j.parent_body().index() == world else name_of[j.parent_body().index()]
        tree.append(TreeJoint(j.name(), _joint_type(plant, j, ctx, src), parent, name_of[j.child_body().index()],
                              _pose(j.frame_on_child().CalcPoseInWorld(ctx))))
    notes = stripped_features(plant, joints, path) + [f"Drake: {w.split(': warning: ')[-1]}" for w in warnings]
    limits = {j.name(): (float(j.position_lower_limits()[0]), float(j.position_upper_limits()[0]))
              for j in joints if j.num_positions() == 1
              and np.isfinite(j.position_lower_limits()[0]) and np.isfinite(j.position_upper_limits()[0])
              and j.position_lower_limits()[0] < j.position_upper_limits()[0]}
    g = np.asarray(plant.gravity_field().gravity_vector(), float)
    got = assemble(links, tree, src, Path(path).stem, base=base, gravity=gravity, file_gravity=tuple(g),
                   file_gravity_from="the plant's (the file's <gravity>, else Drake's default)",
                   repair_inertia=repair_inertia)
    if gravity is None and np.any(g) and not np.any(got.model.gravity):
        notes.append(f"gravity ({' '.join(f'{x:g}' for x in g)}) is not applied: a free base runs without "
                     f"gravity unless --gravity is given")
    return got, notes, limits
