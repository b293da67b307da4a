"""Robot files in any format redham reads: URDF, MJCF, SDF; the one place the format is decided.

:func:`detect_format` reads the root element (``<robot>`` URDF, ``<mujoco>``
MJCF, ``<sdf>`` SDF); the content decides when it names a format, the
extension (``.urdf``; ``.xml``, ``.mjcf``; ``.sdf``, ``.world``) otherwise,
so a malformed file still reaches its own format's parser and gets that
parser's diagnosis.  A file neither identifies is refused.

:func:`load_robot_file` imports it: URDF through redham's own reader
(:mod:`redham.reduction.urdf`), MJCF through MuJoCo's compiler
(:mod:`.mjcf_robot`), SDF through Drake's parser (:mod:`.sdf_robot`).  Every
refusal is one line that starts with ``<file> (<FORMAT>):``; the notes list
what the import stripped (damping, armature, actuators, ...), one per
feature, for the terminal, ``summary.json`` and the report; ``files`` every
file the import read, with its hash (:mod:`.provenance`).
"""
from __future__ import annotations

import io
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from redham.reduction.model import MultibodyModel
from redham.reduction.urdf import import_urdf

from .base import Scenario
from .mjcf_robot import load_mjcf, read_files as read_mjcf_files
from .provenance import outside_note, records
from .sdf_robot import load_sdf, survey as survey_sdf
from .stripped import plural, removed
from .urdf_robot import model_scenario

EXTENSIONS = {".urdf": "URDF", ".xml": "MJCF", ".mjcf": "MJCF", ".sdf": "SDF", ".world": "SDF"}
ROOT_ELEMENTS = {"robot": "URDF", "mujoco": "MJCF", "sdf": "SDF"}


def _nonzero(text: str | None) -> bool:
    try:
        return float(text or 0) != 0
    except ValueError:              # redham's reader ignores <dynamics>, so an unreadable value is not refused
        return True


def _urdf_notes(path: Path, changes=()) -> list[str]:
    """What redham's URDF reader leaves out (it reads links, inertials and joints only), one note per feature.
    ``changes`` non-empty: the file was read leniently (lenient_xml), so it is parsed from its text the same way."""
    text = path.read_bytes()
    root = ET.fromstring(text.strip(b" \t\r\n\0") if changes else text)
    joints = root.findall("joint")
    damped = sum(1 for j in joints if any(_nonzero(d.get(k)) for d in j.findall("dynamics")
                                          for k in ("damping", "friction")))
    limited = sum(1 for j in joints if j.get("type") in ("revolute", "prismatic") and j.find("limit") is not None)
    colliding = sum(1 for ln in root.findall("link") if ln.find("collision") is not None)
    transmissions = len(root.findall("transmission"))
    notes = []
    if damped:
        notes.append(removed(f"damping or friction on {plural(damped, 'joint')}", "damping"))
    if limited:
        notes.append(removed(f"limits on {plural(limited, 'joint')}", "limits"))
    if transmissions:
        notes.append(removed(plural(transmissions, "transmission"), "actuators"))
    if colliding:
        notes.append(removed(f"collision geometry of {plural(colliding, 'link')}", "contacts"))
    return notes


@dataclass(frozen=True)
class ImportOptions:
    """The import options of ``redham validate`` for vendor files, one object for the command line and the API
    (``redham.ImportOptions``).  Each changes the robot only as it says, and the import states each change.

    * ``repair_inertia`` (``--repair-inertia``, every format): a merged body that is not physical because of a
      rounding-size triangle-inequality violation or a massless link's inertia is repaired
      (:mod:`redham.reduction.link_tree`).
    * ``mimic_independent`` (``--mimic-independent``, URDF): each ``<mimic>`` joint moves as an independent joint.
    * ``lenient_xml`` (``--lenient-xml``, URDF): whitespace before the XML declaration and NUL bytes after the
      document are removed.
    * ``drop_equality`` (``--drop-equality``, MJCF): equality constraints are dropped, each stated; the coupling
      is then neither simulated nor checked.
    """

    repair_inertia: bool = False
    mimic_independent: bool = False
    lenient_xml: bool = False
    drop_equality: bool = False

    def asked(self) -> list[str]:
        """The options set, as the command line spells them."""
        return [f"--{k.replace('_', '-')}" for k, v in vars(self).items() if v]


#: The formats each option applies to
APPLIES = {"--repair-inertia": ("URDF", "MJCF", "SDF"), "--mimic-independent": ("URDF",), "--lenient-xml": ("URDF",),
           "--drop-equality": ("MJCF",)}

#: format -> the files its parser reads, checked regular before it runs, and notes on what the file leaves to
#: the format's defaults (:mod:`.provenance`); redham's URDF reader reads the file alone
SURVEYS = {"URDF": lambda p: ([p], []), "MJCF": lambda p: (read_mjcf_files(p), []), "SDF": survey_sdf}


def _load_urdf(path: Path, base, gravity, options: ImportOptions):
    got = import_urdf(path, base=base, gravity=gravity, repair_inertia=options.repair_inertia,
                      mimic="independent" if options.mimic_independent else "refuse", lenient_xml=options.lenient_xml)
    return got.model, _urdf_notes(path, got.changes), got.limits, got.changes, got.base, {}


def _load_mjcf(path: Path, base, gravity, options: ImportOptions):
    got, notes, limits, offsets = load_mjcf(path, base, gravity, repair_inertia=options.repair_inertia,
                                            drop_equality=options.drop_equality)
    return got.model, notes, limits, got.changes, got.base, offsets


def _load_sdf(path: Path, base, gravity, options: ImportOptions):
    got, notes, limits = load_sdf(path, base, gravity, repair_inertia=options.repair_inertia)
    return got.model, notes, limits, got.changes, got.base, {}


#: format -> loader(path, base, gravity, options) -> (model, notes, limits, changes, base, offsets)
LOADERS = {"URDF": _load_urdf, "MJCF": _load_mjcf, "SDF": _load_sdf}


@dataclass(frozen=True)
class RobotImport:
    """A robot file's reference model, its format and the notes on what its import stripped."""

    model: MultibodyModel
    format: str
    notes: tuple[str, ...]
    source: str
    limits: dict = field(default_factory=dict)        # joint or coordinate name -> (lower, upper), model coordinates
    changes: tuple[str, ...] = ()                      # what the options changed (--repair-inertia, ...)
    files: tuple[dict, ...] = ()                       # every file the import read: path, sha256, bytes
    base: dict = field(default_factory=dict)           # the base as summary.json states it (link_tree.Assembly)
    offsets: dict = field(default_factory=dict)        # coordinate index -> the file's value at q = 0 (MJCF ref)


def _root_element(path: Path) -> str | None:
    """The root element's tag, or None when the file is not well-formed XML (or cannot be read).  Whitespace,
    a byte-order mark or NULs before the document are skipped first (a file redham's URDF reader refuses unless
    --lenient-xml, PyBullet reads), so such a URDF named ``.xml`` is still sniffed as URDF, not taken for MJCF;
    the XML declaration and comments before the root are the parser's to skip."""
    try:
        head = path.read_bytes().lstrip(b" \t\r\n\0")
        head = head[3:] if head.startswith(b"\xef\xbb\xbf") else head
        for _, elem in ET.iterparse(io.BytesIO(head.lstrip(b" \t\r\n\0")), events=("start",)):
            return elem.tag
    except (ET.ParseError, OSError, UnicodeError):
        return None
    return None


def detect_format(path) -> str:
    """``URDF``, ``MJCF`` or ``SDF`` (module docstring); a ``ValueError`` for a file that is none of them."""
    p = Path(path)
    by_content = ROOT_ELEMENTS.get(_root_element(p) or "")
    by_extension = EXTENSIONS.get(p.suffix.lower())
    if by_content or by_extension:
        return by_content or by_extension
    root = _root_element(p)
    what = f"its root element is <{root}>" if root else "it is not well-formed XML"
    raise ValueError(f"{p.name}: not a robot file: {what} and its extension {p.suffix or '(none)'!r} names no "
                     f"format (URDF <robot> .urdf, MJCF <mujoco> .xml, SDF <sdf> .sdf)")


def load_robot_file(path, base: str | None = None, gravity=None, options: ImportOptions | None = None) -> RobotImport:
    """The reference model of a URDF, MJCF or SDF file; a one-line ``ValueError`` naming the format otherwise.
    ``base`` None: the file's base, else free (:mod:`redham.reduction.link_tree`)."""
    p = Path(path)
    options = options or ImportOptions()
    fmt = detect_format(p)
    wrong = [o for o in options.asked() if fmt not in APPLIES[o]]
    if wrong:
        raise ValueError(f"{p.name} ({fmt}): {', '.join(wrong)} appl{'y' if len(wrong) > 1 else 'ies'} to "
                         f"{' and '.join(APPLIES[wrong[0]])} files only")
    try:
        files, defaults = SURVEYS[fmt](p)
        model, notes, limits, changes, based, offsets = LOADERS[fmt](p, base, gravity, options)
        notes = [*defaults, *notes, *outside_note(p, files)]
    except ValueError as e:
        line = str(e).splitlines()[0] if str(e) else type(e).__name__
        own = f"{p.name}: "                 # redham's URDF reader names the file only
        line = line[len(own):] if line.startswith(own) else line      # (the model's own checks name no file)
        raise ValueError(line if line.startswith(f"{p.name} ({fmt})") else f"{p.name} ({fmt}): {line}") from None
    return RobotImport(model, fmt, tuple(notes), p.name, limits, tuple(changes), tuple(records(files)), based,
                       offsets)


def robot_file_scenario(path, base: str | None = None, joint_positions=None, joint_rates=None, base_twist=None,
                        duration: float = 1.0, gravity=None, sample_dt: float = 0.01, seed: int | None = None,
                        at_rest: bool = False, options: ImportOptions | None = None,
                        ignore_limits: bool = False) -> Scenario:
    """A robot file's scenario with the validate initial-state convention (a given state, rest, or the default
    excitation drawn with ``seed``, kept inside the file's limits unless ``ignore_limits``); its params record
    the format and the import notes (``params["import"]``), the base (``params["base"]``), the state's
    provenance and the options' changes (:func:`redham.scenarios.urdf_robot.model_scenario`)."""
    imp = load_robot_file(path, base=base, gravity=gravity, options=options)
    tag = imp.format.lower()
    params = {tag: str(path), "base": imp.base, "import": {"format": imp.format, "file": str(path),
                                                            "notes": list(imp.notes), "files": list(imp.files)}}
    try:
        return model_scenario(imp.model, f"{tag}:{Path(str(path)).stem}",
                              f"{path} ({imp.format}) on a {imp.base['kind']} base ({imp.base['how']})",
                              params, imp.base, joint_positions, joint_rates, base_twist, duration, sample_dt,
                              seed=seed, at_rest=at_rest, limits=imp.limits, changes=imp.changes,
                              offsets=imp.offsets, ignore_limits=ignore_limits)
    except ValueError as e:
        raise ValueError(f"{imp.source} ({imp.format}): {e}") from None
