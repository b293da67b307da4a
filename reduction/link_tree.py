"""A tree of links and joints given by their world poses at q = 0, into a :class:`MultibodyModel`.

Every robot format goes through :func:`assemble`: the URDF reader
(:mod:`.urdf`), and the MJCF and SDF importers (``scenarios/mjcf_robot.py``,
``scenarios/sdf_robot.py``), which let the engines' own parsers compute every
rest pose, inertia and joint axis.  Each hands over plain numbers: each link's
mass, its COM frame and link frame in the world at q = 0 and its inertia about
the COM in the COM frame; each joint's parent link (None for the world), child
link, redham joint type and joint frame in the world at q = 0.  This module
makes the modelling decisions the formats share, in one place:

* **Merge, then judge.**  Links joined by a ``fixed`` joint are one body (a
  *cluster*, named after its head, the link its movable joint moves), as
  Pinocchio, Drake and the engines merge them.  Its mass is the members'
  total; its COM frame is the one contributing member's own (so an unmerged
  link keeps its inertial frame exactly) or a frame at the combined COM with
  the head's link axes holding the parallel-axis sum.  Only the merged body is
  judged: a massless frame or a point mass on a fixed joint is legal when the
  body it merges into is physical.  A merged body that is not physical is
  refused naming the body, its links and their own problems, and the option
  (``--repair-inertia``) or edit that helps.  ``repair_inertia`` repairs only
  a body that needs it: each member whose principal moments violate the
  triangle inequality by at most :data:`INERTIA_REPAIR_MAX` is projected onto
  it (:func:`nearest_valid_inertia`), a massless member's inertia is dropped,
  and the body merged again.  Every problem of the file is listed in one
  refusal (``refusals`` carries the format's own, e.g. ``<mimic>``).
* **One base rule** (:func:`assemble`'s ``base``, ``None`` = not asked):

  - a root link with no joint of its own is mounted as ``base`` says, ``free``
    when not asked: ``free`` on a free joint ``root_joint`` whose frame is the
    root link frame at the world identity (the whole tree is moved there),
    ``planar`` on an SE(2) joint in the world XY plane, ``fixed`` welded to
    the world (part of the ground);
  - a file that attaches its root to the world itself states the base: one
    free joint (URDF ``floating`` from ``world``, MJCF ``<freejoint>``) is a
    free base, one weld (URDF ``fixed`` to ``world``, an SDF weld) a fixed
    one, other joints to the world (hinges, slides) hold the robot as the
    file says (``fixed``: the world is the ground).  An asked ``base`` that
    differs replaces the file's single free joint (``fixed`` welds the body
    where the file puts it), stating it in ``changes``; a weld or joints
    that hold the robot are never replaced (the base record says the asked
    ``base`` does not apply).
    Jointless roots next to joints to the world are welded (as MuJoCo does)
    unless ``base`` says otherwise.
  - Gravity: ``gravity`` if given; otherwise none on a free base (a
    free-floating system, docs/design.md) and the file's (``file_gravity``,
    described by ``file_gravity_from``) on anything else.

The result carries the base as summary.json states it (:attr:`Assembly.base`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import joints as J, lie
from .model import Body, Joint, MultibodyModel, lumped_inertia, validate_inertia

#: Name of the free (or planar) joint that mounts a jointless root link.
FREE_JOINT_NAME = "root_joint"

BASE_KINDS = ("free", "fixed", "planar")

#: The largest triangle-inequality violation ``(C - A - B) / C`` that ``repair_inertia`` repairs.  The
#: vendor files met so far violate it by 0.7 % (xarm6 link2, TwoJointRobot) to 4.2 % (mini_cheetah
#: thigh_fr): principal moments rounded to three or four digits; 80 % (spherical_joint_limit) is no rounding.
INERTIA_REPAIR_MAX = 0.05

#: The repaired moments obey A + B >= (1 + margin) C: on the boundary itself, the engines' own float64 tests of
#: the triangle inequality (on their own eigen-decompositions, ~1e-16 relative) fail half the time (MuJoCo
#: refuses the model, PyBullet zeroes the inertia); 1e-9 is far above that round-off and moves the moments by
#: 1e-9 of C more than the exact projection.
REPAIR_MARGIN = 1e-9

_MOUNT = {"free": "on a free joint", "fixed": "welded to the world",
          "planar": "on a planar joint in the world XY plane"}


@dataclass(frozen=True)
class Link:
    """A link at q = 0: mass, COM frame and link frame in the world, inertia about the COM in the COM frame."""

    name: str
    mass: float
    com_pose: np.ndarray
    inertia: np.ndarray
    link_pose: np.ndarray


@dataclass(frozen=True)
class TreeJoint:
    """A joint at q = 0: its type, parent link (None: the world), child link and world frame."""

    name: str
    type: J.JointType
    parent: str | None
    child: str
    pose: np.ndarray


@dataclass(frozen=True)
class Assembly:
    """The model, its base as summary.json states it, and what the import changed (one sentence each)."""

    model: MultibodyModel
    base: dict          # kind, from (file / option / default), how, joint, start, gravity, gravity_from
    changes: tuple[str, ...]

    @property
    def base_dofs(self) -> int:
        """The coordinates of the base joint (model.joints[0]) on a free or planar base, else 0."""
        return self.model.joints[0].type.dof if self.base["joint"] is not None else 0


def triangle_violation(I: np.ndarray) -> float:
    """``(C - A - B) / C`` of the principal moments A <= B <= C: > 0 where the triangle inequality fails."""
    a, b, c = np.linalg.eigvalsh(0.5 * (I + I.T))
    return float((c - a - b) / c) if c > 0 else 0.0


def nearest_valid_inertia(I: np.ndarray) -> np.ndarray:
    """The Frobenius-nearest inertia obeying A + B >= (1 + REPAIR_MARGIN) C: the principal axes kept, the
    principal moments projected onto that half-space (``d`` added to A and B, taken from C)."""
    ev, U = np.linalg.eigh(0.5 * (I + I.T))
    m = REPAIR_MARGIN
    d = max(0.0, (ev[2] * (1 + m) - ev[0] - ev[1]) / (3.0 + m))
    fixed = U @ np.diag(ev + np.array([d, d, -d])) @ U.T
    return 0.5 * (fixed + fixed.T)


# --------------------------------------------------------------------------- merge, then judge

def _merged(head: Link, members: list[Link]) -> Body:
    """The body of a cluster (``members[0] is head``): see the module docstring."""
    parts = [ln for ln in members if ln.mass > 0 or np.any(ln.inertia != 0)]
    if len(parts) == 1 and parts[0].mass > 0:
        ln = parts[0]
        return Body(head.name, ln.mass, np.array(ln.inertia, float), ln.com_pose, head.link_pose)
    m, frame, Jc = lumped_inertia([(ln.mass, ln.com_pose, ln.inertia) for ln in parts], head.link_pose[:3, :3])
    return Body(head.name, m, Jc, frame, head.link_pose)


def _problem(body: Body) -> str | None:
    try:
        validate_inertia(body.name, body.mass, body.inertia)
    except ValueError as e:
        return str(e).split(": ", 1)[-1]
    return None


def _own_problems(members: list[Link]) -> tuple[list[str], bool]:
    """Each member's own problem as a body, and whether --repair-inertia addresses all of them."""
    out, repairable = [], True
    for ln in members:
        if ln.mass == 0:
            if np.any(ln.inertia != 0):
                out.append(f"link {ln.name!r} has mass 0 but a non-zero inertia")
            continue
        viol = triangle_violation(ln.inertia)
        ev = np.linalg.eigvalsh(0.5 * (ln.inertia + ln.inertia.T))
        if ev[0] <= 0:
            out.append(f"link {ln.name!r}: inertia is not positive definite (eigenvalues "
                       f"{np.round(ev, 12).tolist()})")
            repairable = False
        elif viol > 1e-9:
            a, b, c = ev
            out.append(f"link {ln.name!r}: inertia violates the triangle inequality ({a:.6g} + {b:.6g} < {c:.6g}, "
                       f"by {viol:.2%})")
            repairable = repairable and viol <= INERTIA_REPAIR_MAX
    return out, repairable and bool(out)


def _repaired(ln: Link, changes: list[str]) -> Link:
    """``ln`` with a rounding-size triangle violation projected away, or a massless link's inertia dropped."""
    I = ln.inertia
    if ln.mass == 0 and np.any(I != 0):
        changes.append(f"link {ln.name!r}: mass 0 with inertia diag {np.diag(I).tolist()} kg m^2: the inertia "
                       f"dropped (a massless link has none)")
        return Link(ln.name, 0.0, ln.com_pose, np.zeros((3, 3)), ln.link_pose)
    viol = triangle_violation(I)
    if ln.mass > 0 and 1e-9 < viol <= INERTIA_REPAIR_MAX and np.linalg.eigvalsh(0.5 * (I + I.T))[0] > 0:
        fixed = nearest_valid_inertia(I)
        changes.append(f"link {ln.name!r}: inertia repaired (triangle inequality violated by {viol:.2%} of the "
                       f"largest principal moment): moments {np.round(np.linalg.eigvalsh(I), 9).tolist()} -> "
                       f"{np.round(np.linalg.eigvalsh(fixed), 9).tolist()} kg m^2, axes kept (Frobenius change "
                       f"{np.linalg.norm(fixed - I):.3g})")
        return Link(ln.name, ln.mass, ln.com_pose, fixed, ln.link_pose)
    return ln


def _cluster_body(head: Link, members: list[Link], repair: bool, changes: list[str],
                  mounted: str | None) -> Body | str:
    """The cluster's body, or the problem that refuses it (one sentence naming body, links and remedy)."""
    what = (f"link {head.name!r}" if len(members) == 1 else
            f"body {head.name!r} (links {[ln.name for ln in members]} merged by fixed joints)")
    if sum(ln.mass for ln in members) <= 0:
        remedy = (f"; --base fixed welds the root to the world, a {mounted} base cannot be massless" if mounted else
                  "; give one of its links a mass in the file, or weld it (a fixed joint) to a massive link")
        return (f"{what} has zero mass: the reference cannot represent a massless moving body (PyBullet reads "
                f"mass 0 as static){remedy}")
    body = _merged(head, members)
    problem = _problem(body)
    if problem is None:
        return body
    own, repairable = _own_problems(members)
    if repair and repairable:
        trial: list[str] = []
        body = _merged(head, [_repaired(ln, trial) for ln in members])
        if _problem(body) is None:
            changes += trial
            return body
    if repairable and not repair:
        remedy = (f"--repair-inertia replaces it by the nearest valid inertia (violations up to "
                  f"{INERTIA_REPAIR_MAX:.0%}) and drops a massless link's inertia")
    elif any("triangle" in p for p in own) and not repairable:
        remedy = (f"--repair-inertia repairs violations up to {INERTIA_REPAIR_MAX:.0%}; this one is no rounding: "
                  f"edit the link's <inertia> in the file")
    else:
        remedy = "edit the file: give the links a physical inertia, or weld the body to a massive link"
    if len(members) == 1 and own:
        return f"{own[0]}; {remedy}"
    return f"{what}: merged body: {problem}" + (f"; its links: {'; '.join(own)}" if own else "") + f"; {remedy}"


def refusal(src: str, problems: list[str]) -> ValueError:
    """One ``ValueError`` listing every problem of a file (one line)."""
    if len(problems) == 1:
        return ValueError(f"{src}: {problems[0]}")
    return ValueError(f"{src}: {len(problems)} problems: " + " ".join(f"({k}) {p}" for k, p in
                                                                     enumerate(problems, 1)))


# --------------------------------------------------------------------------- the base rule

def _file_base(world: list[TreeJoint], roots: list[str]) -> tuple[str | None, str]:
    """What the file states about the base: (kind or None, how)."""
    if not world:
        return None, ""
    if not roots and len(world) == 1 and world[0].type.name == "free":
        return "free", f"the file's free joint {world[0].name!r} of {world[0].child!r}"
    if not roots and len(world) == 1 and world[0].type.dof == 0:
        return "fixed", f"the file welds {world[0].child!r} to the world (joint {world[0].name!r})"
    names = [j.name for j in world]
    return "fixed", f"the file's joints {names} hold the robot to the world" + (
        f"; the jointless {roots} welded to it" if roots else "")


def _resolve_base(base: str | None, joints: list[TreeJoint], roots: list[str], src: str):
    """(kind, from, how, joints, roots, root mount, changes): the base rule of the module docstring."""
    world = [j for j in joints if j.parent is None]
    stated, how = _file_base(world, roots)
    if stated is None:
        kind = base or "free"
        src_kind = "option" if base else "default"
        how = (f"--base {kind}: " if base else "no --base and no joint to the world in the file: ") + \
              f"the root link {roots[0] if len(roots) == 1 else roots} {_MOUNT[kind]}"
        return kind, src_kind, how, joints, roots, kind, []
    replaceable = stated == "free"          # a weld (a world link, a mocap body) or joints hold the robot
    if base is None or base == stated:
        return stated, "file", how, joints, roots, "fixed", []
    if not replaceable:                     # the file's statement stands, and the base record says so
        return stated, "file", f"{how} (--base {base} does not apply to it)", joints, roots, "fixed", []
    w = world[0]
    change = (f"{how} replaced: --base {base}: {w.child!r} {_MOUNT[base]}" +
              (f" ({FREE_JOINT_NAME})" if base != "fixed" else ""))
    return base, "option", f"--base {base} (the file: {how})", [j for j in joints if j is not w], [w.child], \
        base, [change]


def assemble(links: list[Link], joints: list[TreeJoint], src: str, name: str, base: str | None = None,
             gravity=None, file_gravity=(0.0, 0.0, -9.81), file_gravity_from: str = "the file's",
             free_chart: str = "YXZ", repair_inertia: bool = False, refusals=()) -> Assembly:
    """The reference model of the tree (see the module docstring); ``links`` and ``joints`` in file order."""
    if base is not None and base not in BASE_KINDS:
        raise ValueError(f"base must be 'free', 'fixed' or 'planar', got {base!r}")
    by_name = {ln.name: ln for ln in links}
    parent_joint = {j.child: j for j in joints}
    roots = [ln.name for ln in links if ln.name not in parent_joint]
    kind, kind_from, how, joints, roots, mount, changes = _resolve_base(base, joints, roots, src)
    if mount != "fixed" and len(roots) > 1:
        raise ValueError(f"{src}: {len(roots)} links have no joint ({', '.join(roots)}): one {mount} base only; "
                         f"weld them with --base fixed or give them joints")
    # head_of: the link whose joint moves each link's cluster; None for the ground
    head_of: dict[str, str | None] = {r: (None if mount == "fixed" else r) for r in roots}
    for j in _parents_first(joints, roots, src):
        parent_head = None if j.parent is None else head_of[j.parent]
        head_of[j.child] = parent_head if j.type.dof == 0 else j.child
    members: dict[str, list[Link]] = {}
    for ln in links:
        if head_of[ln.name] is not None:
            members.setdefault(head_of[ln.name], []).append(ln)
    problems = list(refusals)
    if not members:
        problems.append("nothing moves: every link is welded to the world")
        raise refusal(src, problems)
    heads = [ln.name for ln in links if head_of[ln.name] == ln.name]
    index = {h: k for k, h in enumerate(heads)}
    mounted = head_of[roots[0]] is not None if roots else False
    bodies = []
    for h in heads:
        b = _cluster_body(by_name[h], members[h], repair_inertia, changes,
                          mount if mounted and h == roots[0] else None)
        (problems.append if isinstance(b, str) else bodies.append)(b)
    if problems:
        raise refusal(src, problems)
    tree_joints, to_origin, base_joint = [], np.eye(4), None
    if mounted:
        names = {j.name for j in joints}
        base_joint = FREE_JOINT_NAME
        while base_joint in names:
            base_joint += "_"
        # the base link frame is the mount's joint frame, at the world identity: move the whole tree there
        to_origin = lie.se3_inv(by_name[roots[0]].link_pose)
        bodies = [Body(b.name, b.mass, b.inertia, to_origin @ b.com_pose, to_origin @ b.link_pose) for b in bodies]
        tree_joints.append(Joint(base_joint, J.free(free_chart) if mount == "free" else J.planar(), -1,
                                 index[roots[0]], np.eye(4)))
    movable = [j for j in joints if j.type.dof > 0]
    if kind == "free" and kind_from == "file":          # the file's free joint is the base: first
        base_joint = next(j.name for j in movable if j.parent is None)
        movable.sort(key=lambda j: j.name != base_joint)
    for j in movable:
        parent = -1 if j.parent is None or head_of[j.parent] is None else index[head_of[j.parent]]
        tree_joints.append(Joint(j.name, j.type, parent, index[j.child], to_origin @ j.pose))
    if gravity is not None:
        g, g_from = tuple(float(x) for x in gravity), "option --gravity"
    elif kind == "free":
        g, g_from = (0.0, 0.0, 0.0), "none: a free base is a free-floating system (--gravity adds one)"
    else:
        g, g_from = tuple(float(x) for x in file_gravity), file_gravity_from
    start = ("the base link frame at the world identity" if mounted else
             "the base at its pose in the file" if base_joint is not None else "the root where the file puts it")
    record = {"kind": kind, "from": kind_from, "how": how, "joint": base_joint, "start": start,
              "gravity": list(g), "gravity_from": g_from}
    return Assembly(MultibodyModel(bodies, tree_joints, gravity=g, name=name), record, tuple(changes))


def _parents_first(joints: list[TreeJoint], roots: list[str], src: str) -> list[TreeJoint]:
    """The joints ordered so that each parent link is placed before its children (file order otherwise)."""
    placed, out, left = set(roots) | {None}, [], list(joints)
    while left:
        ready = [j for j in left if j.parent in placed]
        if not ready:
            raise ValueError(f"{src}: links {[j.child for j in left]} are not connected to a root: the joints "
                             f"form a cycle")
        for j in ready:
            placed.add(j.child)
            out.append(j)
        left = [j for j in left if not any(j is r for r in ready)]    # identity: joints may share a name
    return out
