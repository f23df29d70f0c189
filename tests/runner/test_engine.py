"""The engines: results in task order, the chained second stage, and the process pools' life."""

from __future__ import annotations

import gc
import importlib.util
import os
import subprocess
import sys
import time

import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data.runner.engine import _worker_up, discard_pool, make_pool, new_pool, run_chained, run_tasks

ENGINES = [("local", 1), ("local", 2)] + ([("ray", 2)] if importlib.util.find_spec("ray") else [])


def square(x: int) -> int:
    return x * x


def record(path_and_value: tuple[str, int]) -> int:
    """A second-stage task: leaves its value where the test can see it (its result is not kept)."""
    path, value = path_and_value
    with open(path, "a") as f:
        f.write(f"{value}\n")
    return value


def fail_on_three(x: int) -> int:
    if x == 3:
        raise ValueError("three")
    return x


def worker_state(_: int) -> tuple[int, int]:
    return os.getpid(), gc.get_freeze_count()


@pytest.mark.parametrize("engine,workers", ENGINES)
def test_run_chained_runs_every_follow_up_and_keeps_task_order(engine, workers, tmp_path):
    log = tmp_path / "log.txt"
    seen_first: list[int] = []
    then_done = [0]

    def follow(i: int, r: int) -> list[tuple[str, int]]:
        assert r == i * i  # each result arrives with its own task index
        return [(str(log), 100 * i + j) for j in range(i % 3)]

    out = run_chained(
        square,
        list(range(7)),
        follow,
        record,
        engine,
        workers,
        on_first=seen_first.append,
        on_then=lambda: then_done.__setitem__(0, then_done[0] + 1),
    )
    assert out == [i * i for i in range(7)]
    assert sorted(seen_first) == list(range(7))
    expected = sorted(100 * i + j for i in range(7) for j in range(i % 3))
    assert sorted(int(v) for v in log.read_text().split()) == expected
    assert then_done[0] == len(expected)


def test_a_pool_is_kept_between_calls_and_replaced_after_a_failure():
    pool = make_pool("local", 2)
    assert make_pool("local", 2) is pool
    assert make_pool("local", 1) is None and make_pool("ray", 2) is None
    assert run_tasks(square, [1, 2, 3], "local", 2) == [1, 4, 9]
    assert make_pool("local", 2) is pool  # run_tasks used the kept pool and left it running
    with pytest.raises(ValueError, match="three"):
        run_tasks(fail_on_three, [1, 2, 3, 4], "local", 2)
    fresh = make_pool("local", 2)
    assert fresh is not pool
    assert run_tasks(square, [5], "local", 2, pool=fresh) == [25]
    with pytest.raises(ValueError, match="three"):
        run_chained(fail_on_three, [1, 3], lambda i, r: [], square, "local", 2)
    assert make_pool("local", 2) is not fresh
    discard_pool(make_pool("local", 2))


def test_workers_freeze_what_they_inherit_out_of_the_collector():
    pool = make_pool("local", 2)
    states = run_tasks(worker_state, list(range(8)), "local", 2, pool=pool)
    # the first task may run in this process while the workers start; every other runs in one
    in_workers = [frozen for pid, frozen in states if pid != os.getpid()]
    assert len(in_workers) >= 7
    assert all(frozen > 1000 for frozen in in_workers)  # the preloaded modules' objects


def _three_first_tasks(pool, meanwhile) -> list[tuple[int, int]]:
    """Three first-stage tasks and no second stage on ``pool``: each one's (pid, gc freeze count)."""
    return run_chained(
        worker_state, list(range(3)), lambda i, r: [], None, "local", 2, pool=pool, meanwhile=meanwhile
    )


def test_once_a_worker_is_up_the_first_task_goes_to_the_pool_too_and_meanwhile_runs_once():
    pool = new_pool(2)
    try:
        deadline = time.monotonic() + 60
        while not _worker_up(pool):
            assert time.monotonic() < deadline, "no worker started in a minute"
            time.sleep(0.01)
        calls = []
        states = _three_first_tasks(pool, meanwhile=lambda: calls.append(len(calls)))
        assert all(pid != os.getpid() for pid, _ in states)
        assert calls == [0]
    finally:
        pool.shutdown()


def test_while_no_worker_is_up_this_process_does_its_meanwhile_first_then_hands_over(monkeypatch):
    """What this process needs later is done while the pool starts; a worker up by its end
    takes the first task too (warm), instead of this process importing that task's readers."""
    import vla0_data.runner.engine as engine

    pool = new_pool(2)
    up: list[int] = []
    try:
        monkeypatch.setattr(engine, "_worker_up", lambda p: bool(up))  # up once meanwhile ends
        states = _three_first_tasks(pool, meanwhile=lambda: up.append(1))
    finally:
        pool.shutdown()
    assert up == [1]
    assert all(pid != os.getpid() for pid, _ in states)


def test_once_the_workers_are_forked_the_first_task_goes_to_the_pool_too(monkeypatch):
    """Queuing the later tasks waits for the workers' processes to be forked; they are up
    moments later with their imports done, so this process does not run the first task cold."""
    import vla0_data.runner.engine as engine

    pool = new_pool(2)
    try:
        monkeypatch.setattr(engine, "_worker_up", lambda p: False)  # none up when asked
        states = _three_first_tasks(pool, meanwhile=None)
    finally:
        pool.shutdown()
    assert all(pid != os.getpid() for pid, _ in states)


def test_with_one_task_and_no_worker_on_its_way_this_process_runs_it(monkeypatch):
    import vla0_data.runner.engine as engine

    pool = new_pool(2)
    try:
        monkeypatch.setattr(engine, "_worker_up", lambda p: False)
        monkeypatch.setattr(engine, "_forked", lambda p: False)
        states = run_chained(worker_state, [0], lambda i, r: [], None, "local", 2, pool=pool)
    finally:
        pool.shutdown()
    assert [pid for pid, _ in states] == [os.getpid()]


@pytest.mark.parametrize("engine,workers", ENGINES)
def test_meanwhile_runs_once_before_the_first_follow_on_every_engine(engine, workers):
    """What ``follow`` relies on (export's output folder, made ready in its meanwhile) is done
    before any first-stage result is followed, in one process, in a pool and on Ray."""
    events: list[str] = []

    def follow(i: int, r: int) -> list[int]:
        events.append("follow")
        return []

    mark = lambda: events.append("meanwhile")  # noqa: E731
    run_chained(square, [1, 2, 3], follow, None, engine, workers, meanwhile=mark)
    assert events == ["meanwhile", "follow", "follow", "follow"]


@pytest.mark.parametrize("engine,workers", ENGINES)
@pytest.mark.parametrize("n", [1, 3])
def test_idle_runs_once_after_the_last_follow_on_every_engine(engine, workers, n, tmp_path):
    """Export imports what its assembly needs once every episode is handed out: after the last
    first-stage result is followed, before the run returns, once, on every engine (here on warm
    workers: a pool still forking its workers is the next test's)."""
    from vla0_data.runner.engine import make_pool, run_tasks

    if engine == "local" and workers > 1:
        run_tasks(square, [1, 2], engine, workers)  # the pool's workers up
        pool = make_pool(engine, workers)
    else:
        pool = None
    log = tmp_path / "log.txt"
    events: list[str] = []

    def follow(i: int, r: int) -> list[tuple[str, int]]:
        events.append("follow")
        return [(str(log), i)]

    run_chained(
        square, list(range(n)), follow, record, engine, workers, pool=pool, idle=lambda: events.append("idle")
    )
    assert events == ["follow"] * n + ["idle"]
    assert sorted(log.read_text().split()) == [str(i) for i in range(n)]


IDLE_BEFORE_THE_FORK = """
from vla0_data.runner import engine
if __name__ == "__main__":
    events = []
    pool = engine.new_pool(2)  # its fork server starts now: its preload takes most of a second
    def follow(i, r):
        events.append("follow")
        return [i]
    engine.run_chained(abs, list(range(N)), follow, abs, "local", 2, pool=pool,
                       idle=lambda: events.append("idle" if not engine._forked(pool) else "late"))
    pool.shutdown()
    print(events)
"""


@pytest.mark.parametrize("n", [1, 3])
def test_idle_runs_while_the_workers_are_forked_when_a_submit_would_wait_for_them(n):
    """The fork server's preload is the start-up's longest part, with a core free: ``idle``
    runs then, rather than beside the workers' work. With several first-stage tasks, before
    they are queued; with one, which this process runs itself meanwhile, before its second
    stage is queued."""
    proc = procs.run(
        [sys.executable, "-c", IDLE_BEFORE_THE_FORK.replace("N", str(n))],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    expected = ["follow", "idle"] if n == 1 else ["idle"] + ["follow"] * n
    assert proc.stdout.strip().splitlines()[-1] == str(expected)


def _endpoint_seen(_: int) -> str | None:
    return os.environ.get("VLA0_S3_ENDPOINT")


def test_workers_use_the_object_store_environment_of_their_caller(monkeypatch):
    """Workers fork from a fork server that keeps the environment it started with; a pool's
    workers take the storage variables (endpoint, credentials) of the process using it now."""
    from vla0_data.runner.engine import make_pool, run_tasks

    make_pool("local", 2)  # the fork server and a pool exist before the variable is set
    for endpoint in ("http://127.0.0.1:1", "http://127.0.0.1:2"):
        monkeypatch.setenv("VLA0_S3_ENDPOINT", endpoint)
        seen = run_tasks(_endpoint_seen, [0, 1, 2, 3], "local", 2, pool=make_pool("local", 2))
        assert seen == [endpoint] * 4


def record_pid(path_and_value: tuple[str, int]) -> int:
    """A second-stage task: leaves its value and the pid that ran it."""
    path, value = path_and_value
    with open(path, "a") as f:
        f.write(f"{value} {os.getpid()}\n")
    return value


def test_until_a_worker_is_up_this_process_works_through_the_second_stage(tmp_path, monkeypatch):
    """While the pool is starting, two tasks a worker wait in its queue and this process runs
    the rest itself, in order; every task runs once."""
    import vla0_data.runner.engine as engine

    log = tmp_path / "log.txt"
    pool = new_pool(2)
    try:
        monkeypatch.setattr(engine, "_worker_up", lambda p: False)  # the workers never report up
        done = []
        run_chained(
            square,
            [3],
            lambda i, r: [(str(log), v) for v in range(10)],
            record_pid,
            "local",
            2,
            pool=pool,
            on_then=lambda: done.append(1),
        )
    finally:
        pool.shutdown()
    runs = [tuple(map(int, line.split())) for line in log.read_text().splitlines()]
    assert sorted(v for v, _ in runs) == list(range(10)) and len(done) == 10
    here = [v for v, pid in runs if pid == os.getpid()]
    assert here == list(range(4, 10))  # the first 2 x 2 went to the pool


# Python 3.11's exit wakes every pool's manager thread without the pool's lock: its wakeup checks
# that the pipe is open, then writes. A manager closing the pipe in between (a pool discarded just
# before the exit, still shutting down) makes the exit print a traceback (EBADF) under a refused
# command's one-line error. Here the wakeup sleeps between its check and its write, so the race is
# lost every time unless the discarded pool is down before the exit.
_WIDENED_WAKEUP = """
import time
import concurrent.futures.process as process

def wakeup(self):
    if not self._closed:
        time.sleep(0.3)
        self._writer.send_bytes(b"")

process._ThreadWakeup.wakeup = wakeup

from vla0_data.runner.engine import discard_pool, make_pool

if __name__ == "__main__":
    pool = make_pool("local", 2)
    assert pool.submit(abs, -1).result() == 1
    discard_pool(pool)
"""


def test_a_discarded_pool_is_down_before_the_process_exits():
    proc = subprocess.run(
        [sys.executable, "-c", _WIDENED_WAKEUP], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr


def warn_and_square(x: int) -> int:
    import warnings

    from vla0_data.errors import Vla0Warning

    warnings.warn("every worker says this", Vla0Warning, stacklevel=1)
    warnings.warn(f"task {x} says this", Vla0Warning, stacklevel=1)
    return x * x


@pytest.mark.parametrize("engine", [e for e, w in ENGINES if w == 2])
def test_our_warnings_in_workers_reach_the_caller_and_a_text_is_said_once(tmp_path, engine):
    """Each worker would say what the others say for the same recording: they hand their warnings
    to the caller, which shows each text once, as one line. On Ray too, whose workers' own output
    never reaches the driver (``log_to_driver=False``)."""
    script = tmp_path / "run.py"
    script.write_text(
        "from tests.runner.test_engine import warn_and_square\n"
        "from vla0_data.cli.entry import show_warnings_as_ours\n"
        "from vla0_data.runner.engine import run_tasks\n"
        "if __name__ == '__main__':\n"
        "    show_warnings_as_ours()\n"
        f"    print(run_tasks(warn_and_square, list(range(6)), {engine!r}, 2))\n"
    )
    from tests import procs
    from tests.conftest import ROOT

    r = procs.run(
        [sys.executable, str(script)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[0, 1, 4, 9, 16, 25]"
    lines = [ln for ln in r.stderr.strip().splitlines() if engine == "local" or ln.startswith("vla0-data")]
    assert lines.count("vla0-data: warning: every worker says this") == 1
    assert sorted(x for x in lines if "task" in x) == [
        f"vla0-data: warning: task {x} says this" for x in range(6)
    ]
    assert len(lines) == 7, r.stderr


def refuse_three(x: int) -> int:
    from vla0_data.errors import Vla0Error

    if x == 3:
        raise Vla0Error("rec/three: unreadable")
    return x


@pytest.mark.parametrize("engine,workers", ENGINES)
def test_a_tasks_error_reaches_the_caller_as_it_was_raised(engine, workers):
    """A refusal in a task is the caller's one line on every engine (on Ray: not Ray's
    ``RayTaskError`` with the worker's traceback in its text)."""
    from vla0_data.errors import Vla0Error

    with pytest.raises(Vla0Error) as e:
        run_tasks(refuse_three, [1, 2, 3, 4], engine, workers)
    assert str(e.value) == "rec/three: unreadable"
