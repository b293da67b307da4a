"""The files a robot import reads: checked before the engine's parser opens them, recorded with their hashes.

Each format's importer lists the files its parser will read (the robot file,
then MJCF ``<include>`` files and assets, SDF ``<include>`` targets) by
following the references the way that parser resolves them
(:func:`redham.scenarios.mjcf_robot.read_files`,
:func:`redham.scenarios.sdf_robot.survey`).  :func:`regular_file` refuses
anything but a regular file among them (a FIFO would block the parser for
ever, a device would feed it without end) before any is opened;
:func:`records` gives ``summary.json`` ``import.files`` (path, SHA-256,
size), which makes a validation reproducible, and :func:`outside_note` says
in one line when one of them lies outside the robot's folder.
"""
from __future__ import annotations

import errno
import hashlib
import os
import re
import stat
import xml.etree.ElementTree as ET
from pathlib import Path


def path_error(p: Path, e: OSError) -> str:
    """Why ``p`` cannot be looked at, from the error of a stat of it: what the user can act on."""
    if e.errno == errno.ENOENT:
        return "does not exist"
    if e.errno == errno.ELOOP:
        return "is a loop of symbolic links (too many levels of symbolic links)"
    if e.errno == errno.ENAMETOOLONG:
        longest = max(len(os.fsencode(c)) for c in p.parts)
        if longest > 255:
            return f"has a name over the file system's limit (a component of {longest} bytes; at most 255)"
        return f"has a name over the system's limit ({len(os.fsencode(str(p)))} bytes in all; at most 4095)"
    if e.errno == errno.ENOTDIR:
        return "is under a path component that is a file, not a folder"
    if e.errno == errno.EACCES:
        return "cannot be read: permission denied"
    return f"cannot be read: {e.strerror or e}"


def file_kind(mode: int) -> str | None:
    """What a non-regular, non-folder file is, in words (None for a regular file or a folder)."""
    for test, name in ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return None


def regular_file(path, what: str) -> Path:
    """``path`` as a regular file (a symbolic link to one is followed), checked by its status alone, before
    anything opens it: a FIFO, a device or a socket would block a reader for ever or stream without end, so
    they are refused with a folder, a symlink loop, a missing file or a name over the file system's limit,
    in one ``ValueError`` line that names ``what`` and says which (the robot path's check,
    :func:`redham.harness.inputs.regular_file`, is this one)."""
    p = Path(path)
    try:
        st = os.stat(p)
    except OSError as e:
        raise ValueError(f"{what} {p} {path_error(p, e)}") from None
    if stat.S_ISDIR(st.st_mode):
        raise ValueError(f"{what} {p} is a folder, not a file")
    kind = file_kind(st.st_mode)
    if kind:
        raise ValueError(f"{what} {p} is {kind}, not a regular file")
    return p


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
    many = len(outside) > 1
    return [f"read {len(outside)} file{'s' if many else ''} outside the robot's folder {folder}: "
            f"{', '.join(outside)} (summary.json import.files has {'their hashes' if many else 'its hash'})"]
