"""Tasks that misbehave in the ways an engine can (for tests of redham.harness.parallel)."""
import os
import signal
import time


def ok(x):
    return x * 2


def raises(x):
    raise FloatingPointError(f"NaN in step at t = {x}")


def segfaults(x):
    os.kill(os.getpid(), signal.SIGSEGV)


def hangs(x):
    time.sleep(3600)


def aborts(x):
    os.abort()


def pid(x):
    return os.getpid()
