"""run_tasks returns what a task returns, None included (a None result was taken for "still running" and
the call never returned)."""
from __future__ import annotations

import time

from redham.harness.parallel import run_tasks


def test_a_task_returning_none_finishes():
    assert run_tasks([(time.sleep, (0.0,)), (abs, (-2,))], workers=1, timeout=60, progress=False) == [None, 2]
