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
from collections.abc import Sequence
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
