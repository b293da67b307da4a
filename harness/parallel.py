"""Run tasks in worker processes so that one engine's crash, hang or blow-up fails only its own run.

Each worker is a separate (spawned) Python process that executes tasks one at
a time.  A task that raises returns its exception as a result; a worker that
dies (segfault, abort) or exceeds the timeout is killed, its task is reported
as failed with the reason, and a fresh worker takes its place, so the rest of
the sweep goes on.

A pipeline of several phases (validate: conformance, references, engines)
runs inside :func:`shared_workers`, so its workers start once: each start is
an interpreter importing the engines, about a second, and the phases would
otherwise pay it again for every worker.
"""
from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import traceback
from contextlib import contextmanager
from multiprocessing.connection import wait
from dataclasses import dataclass
from typing import Any, Callable

from redham.engines.base import load_user_plugins

_CTX = mp.get_context("spawn")


@dataclass
class TaskFailure:
    """What a task that did not return produced instead: the reason, in one sentence."""

    reason: str


PR_SET_PDEATHSIG = 1        # linux/prctl.h


def _die_with_parent(parent: int) -> None:
    """A worker must not outlive the run that started it, even one killed by SIGKILL: the kernel
    kills it with its parent (Linux), and a watchdog thread covers the rest."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:              # the parent died before the prctl took effect
        os._exit(1)

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _worker(conn, parent: int) -> None:
    _die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C is the main process's to handle
    # Engines print warnings of their own; keep them out of the user's terminal.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:                    # the user's plugin engines and joint types, as the main process has them
        load_user_plugins()
        plugin_error = None
    except Exception as e:
        plugin_error = f"{type(e).__name__}: {e}"
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:             # results are sent: skip the teardown of the engines' modules (~0.7 s)
            sys.stderr.flush()
            os._exit(0)
        fn, args = msg
        if plugin_error:
            conn.send(("error", plugin_error))
            continue
        try:
            conn.send(("ok", fn(*args)))
        except BaseException as e:  # a task's exception is its result, not the worker's death
            conn.send(("error", f"{type(e).__name__}: {e}".strip()[:2000] + "\n" + traceback.format_exc()[-4000:]))


class _Worker:
    def __init__(self):
        self.conn, child = _CTX.Pipe()
        self.proc = _CTX.Process(target=_worker, args=(child, os.getpid()), daemon=True)
        self.proc.start()
        child.close()
        self.task = None
        self.started = 0.0

    def submit(self, index, fn, args):
        self.task = index
        self.started = time.monotonic()
        self.conn.send((fn, args))

    def kill(self):
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(timeout=5)
        self.conn.close()

    def stop(self):
        try:
            self.conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()


def _describe_exit(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"the engine process died with signal {signal.Signals(-code).name}"
        except ValueError:
            return f"the engine process died with signal {-code}"
    return f"the engine process exited with status {code}"


#: A task's outcome while it has none yet (a task may return None).
_RUNNING = object()

_idle: list[_Worker] | None = None      # inside shared_workers(): live workers no run_tasks call is using


@contextmanager
def shared_workers():
    """Within this block, the workers a :func:`run_tasks` call leaves alive serve the next call; they
    stop when the outermost block ends.  Re-entrant."""
    global _idle
    if _idle is not None:
        yield
        return
    _idle = []
    try:
        yield
    finally:
        idle, _idle = _idle, None
        for w in idle:
            w.stop()


def _take_idle() -> _Worker | None:
    while _idle:
        w = _idle.pop()
        if w.proc.is_alive():
            return w
        w.kill()
    return None


def run_tasks(tasks: list[tuple[Callable, tuple]], workers: int = 2, timeout: float = 600.0,
              on_done: Callable[[int, Any], None] | None = None, labels: list[str] | None = None,
              progress: bool = True) -> list[Any]:
    """Execute ``fn(*args)`` for every task in worker processes; returns results in task order.

    A result is the function's return value, or a :class:`TaskFailure` whose
    reason says what happened (the exception, the signal, the timeout).
    ``on_done(index, result)`` is called as each task finishes (e.g. to write
    the run atomically, so an interrupted sweep keeps every finished run).
    """
    results: list[Any] = [None] * len(tasks)
    pending = list(range(len(tasks)))[::-1]
    pool: list[_Worker] = []
    done = 0
    bar = _Progress(len(tasks), enabled=progress)
    try:
        while done < len(tasks):
            while pending and len([w for w in pool if w.task is not None]) < workers:
                w = next((w for w in pool if w.task is None), None)
                if w is None:
                    w = _take_idle() or _Worker()
                    pool.append(w)
                i = pending.pop()
                w.submit(i, *tasks[i])
                bar.start(labels[i] if labels else str(i))
            busy = [w for w in pool if w.task is not None]
            ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=0.5)
            now = time.monotonic()
            for w in busy:
                i, finished = w.task, _RUNNING
                if w.conn in ready or w.conn.poll():
                    try:
                        status, payload = w.conn.recv()
                        finished = payload if status == "ok" else TaskFailure(payload.splitlines()[0])
                        w.task = None
                    except (EOFError, OSError):     # the pipe closed first: wait for the exit status
                        w.proc.join(timeout=5)
                        finished = TaskFailure(_describe_exit(w.proc.exitcode))
                elif not w.proc.is_alive():
                    finished = TaskFailure(_describe_exit(w.proc.exitcode))
                elif now - w.started > timeout:
                    finished = TaskFailure(f"timed out after {timeout:.0f} s")
                if finished is _RUNNING:
                    continue
                if w.task is not None:   # the worker is dead or hung: replace it
                    w.kill()
                    pool.remove(w)
                results[i] = finished
                done += 1
                bar.update(labels[i] if labels else str(i),
                           "failed" if isinstance(finished, TaskFailure) else "done")
                if on_done:
                    on_done(i, finished)
    except BaseException:           # interrupted (Ctrl-C, SIGTERM) or the caller failed: no worker lingers
        for w in pool:
            w.kill()
        pool.clear()
        raise
    finally:
        for w in pool:
            if _idle is not None and w.task is None and w.proc.is_alive():
                _idle.append(w)
            else:
                w.stop()
        bar.close()
    return results


class _Progress:
    """Progress on stderr: a one-line bar on a terminal; otherwise a line as each task starts and ends
    (task, elapsed), so a log shows what a long run is doing.  REDHAM_PROGRESS=0 silences it."""

    def __init__(self, total: int, enabled: bool = True):
        self.total, self.n = total, 0
        self.enabled = enabled and os.environ.get("REDHAM_PROGRESS") != "0"
        self.bar = self.enabled and sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.started: dict[str, float] = {}

    def start(self, label: str):
        self.started[label] = time.monotonic()
        if self.enabled and not self.bar:
            print(f"redham: start {label}", file=sys.stderr, flush=True)

    def update(self, label: str, outcome: str = "done"):
        self.n += 1
        if not self.enabled:
            return
        el = time.monotonic() - self.started.pop(label, self.t0)
        if self.bar:
            width = 30
            fill = int(width * self.n / max(self.total, 1))
            total = time.monotonic() - self.t0
            sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {self.n}/{self.total} {total:6.1f}s  "
                             f"{label[:50]:<50}")
            sys.stderr.flush()
        else:
            print(f"redham: {outcome} {label} ({el:.1f} s; {self.n}/{self.total})", file=sys.stderr, flush=True)

    def close(self):
        if self.bar and self.total:
            sys.stderr.write("\n")
