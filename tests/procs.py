"""Run a command from a test so that it can never outlive the test.

Every command gets its own session (so its own process group), a timeout, and on timeout, on
any exception (pytest-timeout's included) and after it exits, the whole group is killed:
grandchildren that hold the pipes (torchrun's ranks, DataLoader workers, process pools) go with
it instead of stalling the suite.
"""

from __future__ import annotations

import ast
import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

DEFAULT_TIMEOUT = 600.0


def run(
    cmd: Sequence[str | os.PathLike[str]],
    *,
    timeout: float = DEFAULT_TIMEOUT,
    capture_output: bool = False,
    text: bool = False,
    input: str | bytes | None = None,
    **popen: Any,
) -> subprocess.CompletedProcess:
    """``subprocess.run`` with the command's whole process group killed on timeout and after it."""
    if capture_output:
        popen.setdefault("stdout", subprocess.PIPE)
        popen.setdefault("stderr", subprocess.PIPE)
    if input is not None:
        popen["stdin"] = subprocess.PIPE
    proc = subprocess.Popen(list(map(str, cmd)), text=text, start_new_session=True, **popen)
    try:
        out, err = proc.communicate(input, timeout=timeout)
    except subprocess.TimeoutExpired:
        kill_group(proc.pid)
        out, err = proc.communicate(timeout=30)
        expired = subprocess.TimeoutExpired(proc.args, timeout, out, err)
        expired.pgid = proc.pid  # type: ignore[attr-defined]
        raise expired from None
    except BaseException:
        kill_group(proc.pid)
        proc.communicate(timeout=30)
        raise
    kill_group(proc.pid)  # whatever it left behind
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def kill_group(pgid: int) -> None:
    """Kill process group ``pgid`` and every other process of the session it leads (Ray, for
    one, puts some of its processes in groups of their own)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signal.SIGKILL)
    for pid in session_members(pgid):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGKILL)


def dump_and_kill(proc: subprocess.Popen) -> str:
    """What a command that is stuck was doing: each Python process of its session prints every
    thread's stack (SIGABRT, with the command started under ``PYTHONFAULTHANDLER=1``), then the
    session is killed; the command's stderr, read to its end."""
    for pid in sorted(session_members(proc.pid), reverse=True):  # one at a time, workers first
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGABRT)
        end = time.monotonic() + 2
        while time.monotonic() < end and pid in session_members(proc.pid):
            time.sleep(0.05)
    try:
        _, err = proc.communicate(timeout=30)
    finally:
        kill_group(proc.pid)
    return err if isinstance(err, str) else (err or b"").decode(errors="replace")


def session_members(sid: int) -> list[int]:
    """Pids of the live (not zombie) processes of session ``sid``."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # state is field 3, session field 6
        if fields[0] != "Z" and int(fields[3]) == sid:
            pids.append(int(entry))
    return pids


def imported_after(code: str, modules: Sequence[str], timeout: float = 300.0, **popen: Any) -> list[str]:
    """The modules named in ``modules``, or inside them, that a fresh interpreter has imported
    once it has run ``code``: how a test holds a path to the imports it can do without."""
    probe = (
        "\nimport sys as _sys\n"
        f"_wanted = {tuple(modules)!r}\n"
        "print(sorted(m for m in _sys.modules if any(m == w or m.startswith(w + '.') for w in _wanted)))\n"
    )
    res = run([sys.executable, "-c", code + probe], capture_output=True, text=True, timeout=timeout, **popen)
    assert res.returncode == 0, res.stderr
    return ast.literal_eval(res.stdout.strip().splitlines()[-1])


# ``python -c`` this, then a log path and the CLI's arguments: the command runs as ``vla0-data``
# does, and every module its own process imports off its main thread is logged (an audit hook).
_AUDITED = """
import sys, threading
log = open(sys.argv[1], "w", buffering=1)
def hook(event, args):
    if event == "import" and threading.current_thread() is not threading.main_thread():
        log.write(f"{threading.current_thread().name}: {args[0]}\\n")
sys.addaudithook(hook)
import runpy
sys.argv = ["vla0-data", *sys.argv[2:]]
runpy.run_module("vla0_data", run_name="__main__")
"""


def imported_off_the_main_thread(
    args: Sequence[str | os.PathLike[str]], timeout: float = 300.0, **popen: Any
) -> str:
    """Run ``vla0-data ARGS`` (it must succeed); what its own process imported on a thread other
    than its main one, a ``thread: module`` line each."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        log = os.path.join(tmp, "imports.txt")
        cmd = [sys.executable, "-c", _AUDITED, log, *map(str, args)]
        res = run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL, **popen)
        assert res.returncode == 0, res.stderr
        with open(log) as f:
            return f.read()


# ``python -c`` this with the CLI's arguments after it: the command runs as ``vla0-data`` would,
# except that once the first part of a conversion is written it says so and waits, so a test
# can kill it at that point, not after a guessed delay a fast machine may outrun.
_STOP_AFTER_FIRST_PART = """
import runpy, sys, time
from vla0_data.runner.progress import ChainProgress
real = ChainProgress.did_one
def did_one(self):
    real(self)
    print("first part written", flush=True)
    time.sleep(600)
ChainProgress.did_one = did_one
sys.argv = ["vla0-data", *sys.argv[1:]]
runpy.run_module("vla0_data", run_name="__main__")
"""


def paused_after_first_part(args: Sequence[str | os.PathLike[str]]) -> list[str]:
    """The command line of ``vla0-data ARGS`` that prints ``first part written`` and waits there."""
    return [sys.executable, "-c", _STOP_AFTER_FIRST_PART, *map(str, args)]


def kill_9_after_first_part(
    args: Sequence[str | os.PathLike[str]], at_the_mark: Callable[[], None] | None = None, **popen: Any
) -> None:
    """Run ``vla0-data ARGS`` until its first part is written, call ``at_the_mark`` (the run is
    paused there), then ``kill -9`` it (the driver, as a user's kill would) and the rest of its
    process group."""
    proc = subprocess.Popen(
        paused_after_first_part(args), stdout=subprocess.PIPE, text=True, start_new_session=True, **popen
    )
    try:
        wait_for_the_mark(proc)
        if at_the_mark is not None:
            at_the_mark()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        kill_group(proc.pid)
        proc.wait()


def wait_for_the_mark(proc: subprocess.Popen) -> None:
    """Read the stdout of a :func:`paused_after_first_part` command up to its mark."""
    assert proc.stdout is not None
    said = []
    for line in proc.stdout:  # ends at the mark, or when the command exits without one
        said.append(line.strip())
        if said[-1] == "first part written":
            return
    raise AssertionError(f"the command ended before its first part: {said}")
