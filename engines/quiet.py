"""Keeping what engines' C code writes to the process's stdout and stderr off the user's terminal.

C extensions write to file descriptors 1 and 2 directly, past ``sys.stdout``
and ``sys.stderr``, so silencing them means redirecting the descriptors.
:func:`silenced` does that around a block and restores them even if the block
raises.  Python's own buffers are flushed before (so that nothing printed
earlier is lost) and after (so that anything printed inside is treated like
the C output), and C's stdio buffers are flushed before the descriptors are
restored (a ``printf`` to a redirected stdout would otherwise come out later).
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # no C runtime to reach this way: nothing buffered there
        pass


def _flush_python() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError, OSError):  # closed or replaced stream
            pass


@contextlib.contextmanager
def silenced(*fds: int, drop: bytes | None = None):
    """Keep what is written to the descriptors ``fds`` inside the block from reaching them.

    Without ``drop`` all of it is discarded.  With ``drop`` (a line prefix) only
    the lines starting with it are; the rest is written to its descriptor when
    the block ends.  A descriptor that is not open is left alone.
    """
    _flush_python()
    saved: list[tuple[int, int, object]] = []
    try:
        for fd in fds:
            try:
                keep = os.dup(fd)
            except OSError:  # not open: nothing to silence
                continue
            sink = tempfile.TemporaryFile() if drop is not None else open(os.devnull, "wb")
            saved.append((fd, keep, sink))
            os.dup2(sink.fileno(), fd)
        yield
    finally:
        _flush_python()
        _flush_c_stdio()
        for fd, keep, sink in reversed(saved):
            os.dup2(keep, fd)
            os.close(keep)
            if drop is not None:
                sink.seek(0)
                lines = sink.read().splitlines(keepends=True)
                rest = b"".join(line for line in lines if not line.startswith(drop))
                while rest:
                    rest = rest[os.write(fd, rest):]
            sink.close()
