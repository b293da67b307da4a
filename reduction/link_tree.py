"""A tree of links and joints given by their world poses at q = 0, into a :class:`MultibodyModel`.

The MJCF and SDF importers (``scenarios/mjcf_robot.py``, ``scenarios/sdf_robot.py``)
let the engines' own parsers compute every rest pose, inertia and joint axis,
and hand the result here as plain numbers: each link's mass, its COM frame and
link frame in the world at q = 0 and its inertia about the COM in the COM
frame; each joint's parent link (None for the world), child link, redham
joint type and joint frame in the world at q = 0.  This module makes the
modelling decisions the formats share, in one place:

* Links joined by a ``fixed`` joint are one body (a *cluster*, named after
  its head, the link its movable joint moves), as in :mod:`.urdf`.  Its mass
  is the members' total; its COM frame is the one massive member's own (so an
  unmerged link keeps its inertial frame exactly) or a frame at the combined
  COM with the head's link axes holding the parallel-axis sum.
* A root link with no joint of its own (an SDF link without a joint, an MJCF
  top-level body without joints) is the robot's *base*, mounted as ``base``
  says: ``free`` on a free joint ``root_joint`` whose frame is the base link
  frame at the world identity (the whole tree is moved there), ``planar`` on
  an SE(2) joint in the world XY plane, ``fixed`` welded to the world (part of
  the ground).  A link the file attaches to the world by a joint keeps that
  joint, whatever ``base`` says.  Several bases on free or planar joints are
  refused: validate studies one robot.
* Gravity: ``gravity`` if given; otherwise none for a free base (a
  free-floating system, docs/design.md) and ``grounded_gravity`` (the file's,
  as the engine read it) for anything else.

Every refusal is a ``ValueError`` naming the link.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import joints as J, lie
from .model import Body, Joint, MultibodyModel, lumped_inertia, validate_inertia
from .urdf import FREE_JOINT_NAME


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


def _cluster_body(head: Link, members: list[Link], src: str) -> Body:
    massive = [ln for ln in members if ln.mass > 0]
    merged = f" (with the links welded to it: {[ln.name for ln in members[1:]]})" if len(members) > 1 else ""
    if not massive:
        raise ValueError(f"{src}: link {head.name!r} has zero mass{merged}: the reference cannot represent a "
                         f"massless moving body")
    for ln in massive:
        try:
            validate_inertia(ln.name, ln.mass, ln.inertia)
        except ValueError as e:
            raise ValueError(f"{src}: link {ln.name!r}: {str(e).split(': ', 1)[-1]}") from None
    if len(massive) == 1:
        ln = massive[0]
        return Body(head.name, ln.mass, np.array(ln.inertia, float), ln.com_pose, head.link_pose)
    m, frame, Jc = lumped_inertia([(ln.mass, ln.com_pose, ln.inertia) for ln in massive], head.link_pose[:3, :3])
    try:
        validate_inertia(head.name, m, Jc)
    except ValueError as e:
        raise ValueError(f"{src}: link {head.name!r}{merged}: {str(e).split(': ', 1)[-1]}") from None
    return Body(head.name, m, Jc, frame, head.link_pose)


def assemble(links: list[Link], joints: list[TreeJoint], src: str, name: str, base: str = "free",
             gravity=None, grounded_gravity=(0.0, 0.0, -9.81)) -> MultibodyModel:
    """The reference model of the tree (see the module docstring); ``links`` and ``joints`` in file order."""
    if base not in ("free", "fixed", "planar"):
        raise ValueError(f"base must be 'free', 'fixed' or 'planar', got {base!r}")
    by_name = {ln.name: ln for ln in links}
    parent_joint = {j.child: j for j in joints}
    roots = [ln.name for ln in links if ln.name not in parent_joint]
    if base != "fixed" and len(roots) > 1:
        raise ValueError(f"{src}: {len(roots)} links have no joint ({', '.join(roots)}): one {base} base only; "
                         f"weld them with --base fixed or give them joints")
    # head_of: the link whose joint moves each link's cluster; None for the ground
    head_of: dict[str, str | None] = {r: (None if base == "fixed" else r) for r in roots}
    for j in _parents_first(joints, roots, src):
        parent_head = None if j.parent is None else head_of[j.parent]
        head_of[j.child] = parent_head if j.type.dof == 0 else j.child
    members: dict[str, list[Link]] = {}
    for ln in links:
        if head_of[ln.name] is not None:
            members.setdefault(head_of[ln.name], []).append(ln)
    if not members:
        raise ValueError(f"{src}: nothing moves: every link is welded to the world")
    heads = [ln.name for ln in links if head_of[ln.name] == ln.name]
    index = {h: k for k, h in enumerate(heads)}
    bodies = [_cluster_body(by_name[h], members[h], src) for h in heads]
    tree_joints = []
    mounted = head_of[roots[0]] is not None if roots else False
    if mounted:
        names = {j.name for j in joints}
        mount = FREE_JOINT_NAME
        while mount in names:
            mount += "_"
        # the base link frame is the mount's joint frame, at the world identity: move the whole tree there
        to_origin = lie.se3_inv(by_name[roots[0]].link_pose)
        bodies = [Body(b.name, b.mass, b.inertia, to_origin @ b.com_pose, to_origin @ b.link_pose) for b in bodies]
        tree_joints.append(Joint(mount, J.free() if base == "free" else J.planar(), -1, index[roots[0]], np.eye(4)))
    else:
        to_origin = np.eye(4)
    for j in joints:
        if j.type.dof == 0:
            continue
        parent = -1 if j.parent is None or head_of[j.parent] is None else index[head_of[j.parent]]
        tree_joints.append(Joint(j.name, j.type, parent, index[j.child], to_origin @ j.pose))
    if gravity is None:
        gravity = (0.0, 0.0, 0.0) if mounted and base == "free" else grounded_gravity
    return MultibodyModel(bodies, tree_joints, gravity=gravity, name=name)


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
