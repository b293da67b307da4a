"""One engine's crash, hang or exception fails only its own run; the rest of the sweep goes on."""
import os

import crashers
from redham.harness import parallel
from redham.harness.parallel import TaskFailure, run_tasks, shared_workers


def test_misbehaving_tasks_fail_alone():
    tasks = [(crashers.ok, (1,)), (crashers.segfaults, (0,)), (crashers.ok, (2,)), (crashers.raises, (0.5,)),
             (crashers.hangs, (0,)), (crashers.aborts, (0,)), (crashers.ok, (3,))]
    done = []
    res = run_tasks(tasks, workers=2, timeout=8.0, on_done=lambda i, r: done.append(i), progress=False)
    assert [res[i] for i in (0, 2, 6)] == [2, 4, 6]
    assert isinstance(res[1], TaskFailure) and "SIGSEGV" in res[1].reason
    assert isinstance(res[3], TaskFailure) and "FloatingPointError: NaN in step" in res[3].reason
    assert isinstance(res[4], TaskFailure) and "timed out after 8 s" in res[4].reason
    assert isinstance(res[5], TaskFailure) and "SIGABRT" in res[5].reason
    assert sorted(done) == list(range(len(tasks)))     # every run reported as it finished


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_shared_workers_serve_every_phase_and_stop_at_the_end():
    """A pipeline's phases reuse the workers the first phase started; a worker that died while idle is
    replaced; none outlives the block, and outside it every call starts its own."""
    with shared_workers():
        first = set(run_tasks([(crashers.pid, (0,))] * 4, workers=2, progress=False))
        with shared_workers():                      # re-entrant: an inner pipeline shares the same workers
            second = set(run_tasks([(crashers.pid, (0,))] * 4, workers=2, progress=False))
        assert second == first and len(first) == 2
        victim = parallel._idle[0]
        victim.proc.kill()
        victim.proc.join(5)
        third = set(run_tasks([(crashers.pid, (0,))] * 4, workers=2, progress=False))
        assert victim.proc.pid not in third and len(third) == 2
        assert run_tasks([(crashers.segfaults, (0,))], workers=1, progress=False)[0].reason.endswith("SIGSEGV")
    assert parallel._idle is None
    assert not any(_alive(p) for p in first | third)
    assert set(run_tasks([(crashers.pid, (0,))], workers=1, progress=False)).isdisjoint(first | third)
