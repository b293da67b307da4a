"""The files a robot import reads: checked before the engine's parser opens them, recorded with their hashes.

Each format's importer lists the files its parser will read (the robot file,
then MJCF ``<include>`` files and assets, SDF ``<include>`` targets) by
following the references the way that parser resolves them
(:func:`redham.scenarios.mjcf_robot.read_files`,
:func:`redham.scenarios.sdf_robot.read_files`).  :func:`regular_file`
refuses anything but a regular file among them (a FIFO would block the
parser for ever, a device would feed it without end) before any is opened;
:func:`records` gives ``summary.json`` ``import.files`` (path, SHA-256,
size), which makes a validation reproducible, and :func:`outside_note` says
in one line when one of them lies outside the robot's folder.
"""
from __future__ import annotations

import hashlib
import os
import re
import stat
import xml.etree.ElementTree as ET
from pathlib import Path


def regular_file(path, what: str) -> Path:
    """``path`` (symlinks followed) if it is a regular file; a one-line ``ValueError`` naming ``what`` and
    the kind of file otherwise.  It uses ``os.stat`` only, so a FIFO is refused without being opened."""
    p = Path(path)
    try:
        mode = os.stat(p).st_mode
    except OSError as e:
        raise ValueError(f"{what} {p}: cannot be read ({e.strerror or type(e).__name__})") from None
    if stat.S_ISREG(mode):
        return p
    kind = ("a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else
            "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode) else
            "not a regular file")
    raise ValueError(f"{what} {p} is {kind}, not a regular file: redham reads robot files from regular files only")


def xml_root(path: Path) -> ET.Element | None:
    """The file's root element, or None where it is not well-formed XML (its parser then gives the diagnosis).
    Undeclared namespace prefixes (``<drake:mimic>`` without ``xmlns:drake``, which Drake accepts) are read
    as ``drake_mimic``."""
    try:
        text = path.read_bytes().lstrip(b" \t\r\n\0")
    except OSError:
        return None
    try:
        return ET.fromstring(text)
    except ET.ParseError:
        try:
            return ET.fromstring(re.sub(rb"(</?)([A-Za-z_][\w.-]*):(?=[A-Za-z_])", rb"\1\2_", text))
        except ET.ParseError:
            return None


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def records(files) -> list[dict]:
    """``summary.json`` ``import.files``: each file read, as its absolute path (symlinks resolved), SHA-256 and
    size in bytes, in the order the import meets them (the robot file first)."""
    out = []
    for f in dict.fromkeys(Path(f).resolve() for f in files):
        out.append({"path": str(f), "sha256": sha256(f), "bytes": f.stat().st_size})
    return out


def outside_note(robot, files) -> list[str]:
    """One note naming the files read from outside the robot file's folder (none: no note)."""
    folder = Path(robot).resolve().parent
    outside = [str(f) for f in dict.fromkeys(Path(f).resolve() for f in files) if not f.is_relative_to(folder)]
    if not outside:
        return []
    return [f"read {len(outside)} file{'s' if len(outside) > 1 else ''} outside the robot's folder {folder}: "
            f"{', '.join(outside)} (summary.json import.files has their hashes)"]
