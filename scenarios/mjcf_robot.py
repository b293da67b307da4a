"""MJCF import through MuJoCo's own compiler (``mujoco.MjModel.from_xml_path``), into a reference model.

MuJoCo compiles the file, so every number redham uses is the one MuJoCo
simulates: inertias from geoms and ``density``, default classes, ``fromto``
capsules and cylinders, ``inertiafromgeom``, ``<include>`` files, joint axes
and anchors.  Nothing is parsed by hand.  The importer reads the compiled
model at the file's pose, qpos = qpos0 (see Coordinates below):

* each body's frame (``xpos``, ``xmat``), its COM frame (``xipos``,
  ``ximat``, the principal frame MuJoCo diagonalised) and principal inertia
  (``body_inertia``);
* a body's joints, in MuJoCo's order, form one product joint: MuJoCo applies
  them one after the other about the body frame as each previous joint left
  it, which is the product of exponentials ``exp(q1 xi1) exp(q2 xi2) ...``
  of their twists in the body's rest frame (docs/design.md §2.3).  The joint
  frame has the body's axes and its origin at the ball joint's anchor if
  there is one, else at the first joint's anchor, so hinges through it are
  rotations about the origin.  One hinge is a ``revolute`` joint, one slide a
  ``prismatic``, one ball a ``spherical`` (chart R_X R_Y R_Z), a free joint on
  a top-level body a ``free`` joint; several are a ``product(...)`` of them;
* a body without joints is welded to its parent; a top-level body without
  joints is a jointless root, a ``<freejoint>`` the file's free base
  (:mod:`redham.reduction.link_tree`'s base rule: MuJoCo welds a jointless
  top-level body, which is ``--base fixed``).

Coordinates: the model is read at the file's pose, ``qpos = qpos0`` (every
hinge and slide at its ``ref``, a free body where the file puts it), and
redham's coordinate of a hinge or slide is ``qpos - ref``, so MuJoCo's
``exp((qpos_k - ref_k) xi_k)`` of each of a body's joints, applied in order
about the body's file frame, is the product chart exactly, whatever the refs.
``--joint-positions`` takes MuJoCo's qpos (the file's coordinates) in the
file's joint order; the scenario turns it into q = qpos - ref and records
both.  Ball and free joints use redham's Euler charts, not MuJoCo's
quaternions, about the file's pose.

What the conservative reference does not have (:mod:`.stripped`, and
``REFUSED``): damping, armature, friction loss, joint springs, joint limits,
actuators, tendons, contacts, gravity compensation and fluid forces are
removed, each with a note saying what and how much (validate runs the
conservative system in free space); equality constraints are refused, since
they couple or close chains and so change the system itself, unless
``drop_equality`` (``--drop-equality``) drops them, one note each.  The
joints' ranges bound the default excitation (in redham's coordinates).  A
``<contact><pair>`` is noted with the contacts.  A mocap body is welded to
the world where the file places it (MuJoCo moves it only through
``mocap_pos``, which validate does not drive), with a note.  The file's
gravity applies to a grounded robot (none where the file says
``<flag gravity="disable"/>``, with a note); a free base runs without
gravity unless ``--gravity`` is given (a note says so).  :func:`read_files`
lists the files MuJoCo reads, checked regular before it opens them.

Every refusal is a ``ValueError`` whose message starts with ``<file> (MJCF):``.
MuJoCo is imported when a file is loaded, as the adapters import their engines.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from redham.reduction import joints as J
from redham.reduction.link_tree import Assembly, Link, TreeJoint, assemble

from .provenance import regular_file, xml_root
from .stripped import amount, plural, removed

FORMAT = "MJCF"

REFUSED = {"equality": "equality constraints couple or close chains; the reference is an open chain"}

_HINGE, _SLIDE, _BALL, _FREE = 3, 2, 1, 0
_KIND = {_HINGE: "hinge", _SLIDE: "slide", _BALL: "ball", _FREE: "free"}
_DISABLE_GRAVITY = 1 << 7                # mujoco.mjtDisableBit.mjDSBL_GRAVITY


def _one_line(err: Exception) -> str:
    """MuJoCo's multi-line compiler message as one line."""
    return "; ".join(line.strip() for line in str(err).splitlines() if line.strip())


def compile_mjcf(path):
    """MuJoCo's compiled model of the file and the notes of its deprecation warnings; a ``ValueError`` naming
    the file and format otherwise, also for any other warning while compiling (a NaN in the XML, which MuJoCo
    replaces by a default).  A deprecation warning (``settotalmass`` in 4.0.1: dm_control's cheetah,
    gymnasium's half_cheetah) changes nothing of the model, MuJoCo still applies the attribute, so it is
    stated, not refused."""
    import mujoco
    src = f"{Path(path).name} ({FORMAT})"
    with _mujoco_warnings() as warnings:
        try:
            m = mujoco.MjModel.from_xml_path(str(path))
        except Exception as e:           # MuJoCo raises ValueError for XML and compiler errors alike
            raise ValueError(f"{src}: MuJoCo {mujoco.__version__} does not compile it: {_one_line(e)}") from None
    deprecated = [w for w in warnings if "deprecated" in str(w)]
    others = [w for w in warnings if w not in deprecated]
    if others:
        raise ValueError(f"{src}: MuJoCo {mujoco.__version__} warns while compiling it: {_one_line(others[0])} "
                         f"(it would replace what the file says by a default)")
    return m, [f"MuJoCo {mujoco.__version__} warns: {_one_line(w)} (it still applies it)" for w in deprecated]


@contextlib.contextmanager
def _mujoco_warnings():
    """MuJoCo's warnings collected in a list instead of its own handler's way: printed to the terminal and
    appended to MUJOCO_LOG.TXT in the working folder."""
    import mujoco
    warnings, previous = [], mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(warnings.append)
    try:
        yield warnings
    finally:
        mujoco.set_mju_user_warning(previous)


def read_files(path) -> list[Path]:
    """The files MuJoCo reads to compile the file, each checked a regular file before MuJoCo opens it
    (:mod:`.provenance`): the file, its ``<include>`` and ``<asset><model>`` files (resolved against the main
    file's folder first, then the including file's, as MuJoCo does), then the mesh, height-field, skin and texture files of the
    parsed model (``meshdir`` / ``texturedir`` against the main file's folder).  References that do not
    resolve are left to MuJoCo's own diagnosis."""
    import mujoco
    main = Path(path)
    folder = main.resolve().parent
    files, todo = [main], [main]
    while todo:
        including = todo.pop(0)
        root = xml_root(including)
        refs = [] if root is None else [*root.iter("include"), *(m for a in root.iter("asset") for m in a.iter("model"))]
        for inc in refs:                 # <include file> and <asset><model file> (a model to attach)
            name = inc.get("file") or ""
            found = next((c for c in (folder / name, including.resolve().parent / name)
                          if name and os.path.exists(c)), None)
            if found is not None and found.resolve() not in {f.resolve() for f in files}:
                files.append(regular_file(found, f"{main.name} ({FORMAT}): included file"))
                todo.append(found)
    try:
        with _mujoco_warnings():         # MuJoCo's parser warnings (a NaN, ...) come again from compile_mjcf
            spec = mujoco.MjSpec.from_file(str(main))
    except Exception:                    # MuJoCo's compile gives the diagnosis, in compile_mjcf
        return files
    assets = [(spec.meshdir, a.file) for a in (*spec.meshes, *spec.hfields, *spec.skins)]
    assets += [(spec.texturedir, f) for t in spec.textures for f in (t.file, *t.cubefiles)]
    for where, name in assets:
        if name:
            f = folder / where / (Path(name).name if spec.strippath else name)
            if os.path.exists(f):
                files.append(regular_file(f, f"{main.name} ({FORMAT}): asset file"))
    return files


def _name(m, kind, i: int, fallback: str) -> str:
    import mujoco
    return mujoco.mj_id2name(m, getattr(mujoco.mjtObj, kind), i) or fallback


def stripped_features(m) -> list[str]:
    """One note per feature of the compiled model the reference does not have (:mod:`.stripped`)."""
    notes = []
    for feature, values, per in (("damping", m.dof_damping, "dof"), ("armature", m.dof_armature, "dof"),
                                 ("frictionloss", m.dof_frictionloss, "dof"),
                                 ("springs", m.jnt_stiffness, "joint")):
        hit = values[values != 0]
        if hit.size:
            what = "spring stiffness" if feature == "springs" else feature
            notes.append(removed(f"{what} {amount(hit)} on {plural(hit.size, per)}", feature))
    limited = int(np.count_nonzero(m.jnt_limited))
    if limited:
        notes.append(removed(f"limits on {plural(limited, 'joint')}", "limits"))
    if m.nu:
        notes.append(removed(plural(m.nu, "actuator"), "actuators"))
    if m.ntendon:
        notes.append(removed(plural(m.ntendon, "tendon"), "tendons"))
    colliding = int(np.count_nonzero((m.geom_contype != 0) | (m.geom_conaffinity != 0)))
    if colliding:
        notes.append(removed(f"contacts of {plural(colliding, 'geom')}", "contacts"))
    if m.npair:                     # <contact><pair> collides geoms whatever their contype and conaffinity
        notes.append(removed(f"{plural(m.npair, 'contact pair')} (<contact><pair>)", "contacts"))
    comp = m.body_gravcomp[m.body_gravcomp != 0]
    if comp.size:
        bodies = "1 body" if comp.size == 1 else f"{comp.size} bodies"
        notes.append(removed(f"gravity compensation {amount(comp)} on {bodies}", "gravcomp"))
    if m.opt.density or m.opt.viscosity:
        notes.append(removed(f"fluid density {m.opt.density:g}, viscosity {m.opt.viscosity:g}", "fluid"))
    return notes


def _equality(m, drop: bool, notes: list[str]) -> list[str]:
    """The refusal of the file's equality constraints, or (``drop``) one note per constraint dropped."""
    if not m.neq:
        return []
    import mujoco
    names = [_name(m, "mjOBJ_EQUALITY", k, f"#{k}") for k in range(m.neq)]
    if not drop:
        return [f"{m.neq} equality constraint{'s' if m.neq > 1 else ''} ({', '.join(names)}): {REFUSED['equality']}; "
                f"--drop-equality drops them (the coupling is then neither simulated nor checked)"]
    for k, name in enumerate(names):
        kind = mujoco.mjtEq(int(m.eq_type[k])).name.removeprefix("mjEQ_").lower()
        notes.append(f"equality constraint {name!r} ({kind}) dropped (--drop-equality): the coupling is neither "
                     f"simulated nor checked")
    return []


def _rest_data(m):
    """MuJoCo's kinematics at the file's pose, qpos = qpos0 (each joint at its ``ref``, free joints where the
    file puts their body, ball joints at the identity)."""
    import mujoco
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)
    return d


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    g = np.eye(4)
    g[:3, :3], g[:3, 3] = np.asarray(R, float).reshape(3, 3), p
    return g


def _body_joint(m, b: int, body_pose: np.ndarray, src: str, body: str) -> tuple[J.JointType, np.ndarray] | None:
    """The product joint of body ``b``'s joints and its frame in the world at q = 0 (None: welded)."""
    js = list(range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]))
    if not js:
        return None
    kinds = [int(m.jnt_type[j]) for j in js]
    if _FREE in kinds:
        if len(js) > 1 or m.body_parentid[b] != 0:
            raise ValueError(f"{src}: body {body!r}: a free joint must be the only joint of a top-level body")
        return J.free(), body_pose
    balls = [j for j in js if m.jnt_type[j] == _BALL]
    if len({tuple(m.jnt_pos[j]) for j in balls}) > 1:
        raise ValueError(f"{src}: body {body!r} has ball joints at different anchors")
    origin = np.array(m.jnt_pos[balls[0] if balls else js[0]], float)
    frame = body_pose @ _pose(np.eye(3), origin)
    if len(js) == 1:
        a = np.array(m.jnt_axis[js[0]], float)
        single = {_HINGE: lambda: J.revolute(a), _SLIDE: lambda: J.prismatic(a), _BALL: lambda: J.spherical("XYZ")}
        return single[kinds[0]](), frame
    factors = []
    for j in js:
        a = np.array(m.jnt_axis[j], float) / np.linalg.norm(m.jnt_axis[j])
        p = np.array(m.jnt_pos[j], float) - origin          # the anchor in the joint frame
        coordinate = (_name(m, "mjOBJ_JOINT", j, f"joint{j}"),)
        if m.jnt_type[j] == _BALL:
            factors.append(J.so3_euler("XYZ"))
        elif m.jnt_type[j] == _SLIDE:
            factors.append(J.Subgroup("R", J.twist(v=a)[None], coordinate))
        else:                                                # a rotation about the line through p along a
            factors.append(J.Subgroup("SO(2)", J.twist(v=np.cross(p, a), w=a)[None], coordinate))
    jt = J.JointType(f"product({', '.join(_KIND[k] for k in kinds)})", tuple(factors))
    return jt, frame


def _joint_names(m, b: int) -> str:
    js = range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])
    return "+".join(_name(m, "mjOBJ_JOINT", j, f"joint{j}") for j in js)


def _limits_and_offsets(m, b: int, joint_name: str, first: int) -> tuple[dict, dict]:
    """Body ``b``'s hinge and slide limits in redham's coordinates (q = qpos - ref) and the file's value at
    q = 0 (the ref) per coordinate index, from ``first`` (the body's first coordinate)."""
    limits, offsets = {}, {}
    js = range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])
    k = first
    for j in js:
        dof = {_HINGE: 1, _SLIDE: 1, _BALL: 3, _FREE: 6}[int(m.jnt_type[j])]
        if dof == 1:
            ref = float(m.qpos0[m.jnt_qposadr[j]])
            if ref:
                offsets[k] = ref
            if m.jnt_limited[j] and m.jnt_range[j][0] < m.jnt_range[j][1]:
                key = joint_name if m.body_jntnum[b] == 1 else f"{joint_name}.{_name(m, 'mjOBJ_JOINT', j, f'joint{j}')}"
                limits[key] = (float(m.jnt_range[j][0]) - ref, float(m.jnt_range[j][1]) - ref)
        k += dof
    return limits, offsets


def load_mjcf(path, base: str | None = None, gravity=None, repair_inertia: bool = False,
              drop_equality: bool = False) -> tuple[Assembly, list[str], dict, dict]:
    """The reference model of an MJCF file (with its base), the notes on what was stripped, the joints'
    limits and the joint refs (module docstring)."""
    src = f"{Path(path).name} ({FORMAT})"
    m, notes = compile_mjcf(path)
    notes += stripped_features(m)
    problems = _equality(m, drop_equality, notes)
    d = _rest_data(m)
    links, tree, mocap, jointed = [], [], [], []
    body_names = [_name(m, "mjOBJ_BODY", b, f"body{b}") for b in range(m.nbody)]
    for b in range(1, m.nbody):
        pose = _pose(d.xmat[b], d.xpos[b])
        links.append(Link(body_names[b], float(m.body_mass[b]), _pose(d.ximat[b], d.xipos[b]),
                          np.diag(m.body_inertia[b]).astype(float), pose))
        parent = None if m.body_parentid[b] == 0 else body_names[m.body_parentid[b]]
        try:
            joint = _body_joint(m, b, pose, src, body_names[b])
        except ValueError as e:
            problems.append(str(e).removeprefix(f"{src}: "))
            continue
        if m.body_mocapid[b] >= 0:      # MuJoCo moves it only through mocap_pos, which validate leaves still
            tree.append(TreeJoint(f"{body_names[b]}_mocap", J.fixed(), None, body_names[b], pose))
            mocap.append(body_names[b])
        elif joint is not None:
            tree.append(TreeJoint(_joint_names(m, b), joint[0], parent, body_names[b], joint[1]))
            jointed.append(b)
        elif parent is not None:
            tree.append(TreeJoint(f"{body_names[b]}_weld", J.fixed(), parent, body_names[b], pose))
    if mocap:
        notes.append(f"mocap {'body' if len(mocap) == 1 else 'bodies'} {', '.join(map(repr, mocap))} welded to "
                     f"the world where the file places {'it' if len(mocap) == 1 else 'them'}: MuJoCo moves a "
                     f"mocap body only through mocap_pos and mocap_quat, which validate does not drive")
    file_gravity = np.array(m.opt.gravity, float)
    gravity_from = "the file's (<option gravity>)"
    if m.opt.disableflags & _DISABLE_GRAVITY:      # MuJoCo keeps opt.gravity but applies none
        notes.append(f"the file disables gravity (<flag gravity=\"disable\"/>; its gravity "
                     f"{' '.join(f'{g:g}' for g in file_gravity)} is not used): the model has none unless "
                     f"--gravity is given")
        file_gravity, gravity_from = np.zeros(3), "the file's: none (<flag gravity=\"disable\"/>)"
    got = assemble(links, tree, src, Path(path).stem, base=base, gravity=gravity,
                   file_gravity=tuple(float(g) for g in file_gravity), file_gravity_from=gravity_from,
                   repair_inertia=repair_inertia, refusals=problems)
    limits, offsets = {}, {}
    first = dict(zip((j.name for j in got.model.joints), np.cumsum([0] + [j.type.dof for j in got.model.joints])))
    for b in jointed:
        name = _joint_names(m, b)
        if name in first:
            lim, off = _limits_and_offsets(m, b, name, int(first[name]))
            limits.update(lim)
            offsets.update(off)
    if gravity is None and np.any(file_gravity) and not np.any(got.model.gravity):
        notes.append(f"the file's gravity ({' '.join(f'{g:g}' for g in file_gravity)}) is not applied: a free "
                     f"base runs without gravity unless --gravity is given")
    if offsets:
        notes.append(f"joint coordinates are measured from the file's pose: {plural(len(offsets), 'joint')} with a "
                     f"non-zero ref, MuJoCo's qpos = q + ref (--joint-positions takes qpos)")
    return got, notes, limits, offsets
