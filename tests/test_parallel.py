"""One engine's crash, hang or exception fails only its own run; the rest of the sweep goes on."""
import crashers
from redham.harness.parallel import TaskFailure, run_tasks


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
