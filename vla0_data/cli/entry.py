"""The ``vla0-data`` console script's entry point: as little as possible before the work starts,
and nothing after it ends.

A conversion's workers fork from a fork server that spends most of a second importing the task
modules. It is started here, before the command line itself (typer, rich and every command
module) is imported, so that it imports on another core while this process imports and parses.
The module must stay light for a second reason: multiprocessing re-runs the parent's main script
in every worker, and the script imports this module alone.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import sys
import warnings
from collections.abc import Iterator

from vla0_data.errors import Terminated, Vla0Warning


def show_warnings_as_ours() -> None:
    """Our warnings as one line each (``vla0-data: warning: ...``), each text once however many
    places (this process's readers, the workers' through the pool) give it; others as Python
    shows them."""
    python_show = warnings.showwarning
    if getattr(python_show, "_vla0", False):
        return
    shown: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        if issubclass(category, Vla0Warning):
            if str(message) not in shown:
                shown.add(str(message))
                print(f"vla0-data: warning: {message}", file=sys.stderr, flush=True)
        else:
            python_show(message, category, filename, lineno, file, line)

    show._vla0 = True  # type: ignore[attr-defined]
    warnings.showwarning = show


# At import: the workers, which re-run the console script, print warnings the same way.
show_warnings_as_ours()


def pool_size(argv: list[str]) -> int:
    """How many workers this command line's local process pool will have, or 0 where it will
    run none (and needs no fork server): ``convert`` and ``export`` pool all usable CPUs unless
    ``--workers`` says otherwise. A guess from the raw arguments, made before they are parsed; a
    wrong guess costs an idle process, never a wrong result."""
    if not argv or argv[0] not in ("convert", "export") or {"--help", "--engine"} & set(argv):
        return 0
    for flag, value in zip(argv, [*argv[1:], ""], strict=True):
        if flag.startswith("--workers="):
            flag, value = "--workers", flag.removeprefix("--workers=")
        if flag in ("-w", "--workers"):
            n = int(value) if value.isdigit() else 0  # a bad count is the parser's to report
            return n if n > 1 else 0
    from vla0_data.runner.engine import usable_cpus

    n = usable_cpus()
    return n if n > 1 else 0


def start_server_for(argv: list[str]) -> None:
    """The fork server, with what this command's workers import, if the command will pool.
    The server only: a pool started here would make a command refused at parsing wait for its
    workers to start before it exits."""
    if pool_size(argv):
        from vla0_data.runner.engine import start_fork_server

        start_fork_server(argv[0])


def main() -> None:
    """``vla0-data``: the fork server if the command will pool, then the command line."""
    _open_missing_streams()
    fast_exit = _exit_after_handlers()
    signal.signal(signal.SIGTERM, _terminate)
    code = 1  # what Python exits with after an uncaught exception
    try:
        with json_stdout(sys.argv[1:]):  # before the fork server, whose workers inherit its stdout
            start_server_for(sys.argv[1:])
            from vla0_data.cli.app import main as run

            run()
        code = 0
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else int(e.code is not None)
        raise
    except KeyboardInterrupt:
        code = 130
        raise
    except Terminated:
        code = 143
        raise
    finally:
        fast_exit.code = code


def _open_missing_streams() -> None:
    """A standard stream the process was started without (closed, as ``2>&-`` or a bare daemon
    leaves it) is opened on the null device: Python leaves it None, and the first progress
    line, warning or error would end the command in an AttributeError. What it would have
    carried goes nowhere, as the caller chose."""
    for fd, name, mode in ((0, "stdin", "r"), (1, "stdout", "w"), (2, "stderr", "w")):
        if getattr(sys, name) is not None:
            continue
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)  # the lowest free descriptor: this one
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
        setattr(sys, name, open(fd, mode, closefd=False))  # noqa: SIM115 (the process's own stream)


# While a --json command runs, its stdout's descriptor, set aside (json_stdout).
_JSON_STDOUT: list[int] = []


@contextlib.contextmanager
def json_stdout(argv: list[str]) -> Iterator[None]:
    """With ``--json``, stdout carries the command's one JSON object alone: while the command
    works, whatever else writes there (a library's print, Ray's notices of a lost node from its
    own threads, C code, the workers) goes to stderr, at the descriptor, so that a script's
    ``json.loads`` of stdout holds. ``print_json`` gives stdout back for the report
    (:func:`stdout_back`)."""
    if "--json" not in argv or not _stdout_is_descriptor_1():
        yield
        return
    try:
        os.fstat(2)
    except OSError:  # no stderr to send it to (closed): stdout is left as it is
        yield
        return
    sys.stdout.flush()
    _JSON_STDOUT.append(os.dup(1))
    os.dup2(2, 1)
    try:
        yield
    finally:
        stdout_back()


def _stdout_is_descriptor_1() -> bool:
    try:
        return sys.stdout.fileno() == 1
    except (AttributeError, ValueError, OSError):  # captured (a test's runner) or closed
        return False


def stdout_back() -> None:
    """Stdout's own descriptor back, where :func:`json_stdout` set it aside."""
    if _JSON_STDOUT:
        sys.stdout.flush()
        saved = _JSON_STDOUT.pop()
        os.dup2(saved, 1)
        os.close(saved)


def _terminate(signum: int, frame: object) -> None:
    """SIGTERM handled as SIGINT is: the default action would end the process at once, its
    pools' semaphores left to the resource tracker (which warns of them) and its workers'
    files half-written."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends it at once
    raise Terminated


class _ExitCode:
    code = 0


def _exit_after_handlers() -> _ExitCode:
    """Register, as the first exit handler and so the last to run (they run in reverse order),
    an ``os._exit`` with the command's exit code. Everything Python does at exit before it has
    run: non-daemon threads and pools joined, every other handler (logging, multiprocessing,
    Ray) called. What it skips is the interpreter's teardown of hundreds of modules, a fifth of
    a second after a conversion, with nothing to write: every output file is closed (and synced)
    before the command returns; the standard streams are flushed here. Where a handler was
    registered before this one (a coverage tool's, at start-up), it would be skipped, so
    nothing is registered and the exit is Python's own."""
    state = _ExitCode()
    count = getattr(atexit, "_ncallbacks", None)
    if count is None or count() != 0:
        return state

    def exit_now() -> None:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):  # a closed pipe (``| head``) or stream
                stream.flush()
        os._exit(state.code)

    atexit.register(exit_now)
    return state
