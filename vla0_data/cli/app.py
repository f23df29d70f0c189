"""``vla0-data``: the command group. One module per command (``cli/<command>.py``), each of which
parses its options, calls one Python API function and renders the result.

Bad input ends in one line on stderr and exit code 2, never a traceback (set VLA0_DEBUG=1 to
see one).
"""

from __future__ import annotations

import functools
import os
import sys
from typing import Annotated, Any

import typer

from vla0_data._version import __version__
from vla0_data.cli._shared import WRITING
from vla0_data.cli._show import out, say
from vla0_data.cli.entry import show_warnings_as_ours
from vla0_data.cli.examples import epilog
from vla0_data.cli.extras import missing_extra_message
from vla0_data.errors import Terminated, Vla0Error

# Every command, in the order --help lists them; each is the function of that name in the
# module of that name, vla0_data/cli/<command>.py.
COMMANDS = (
    "stats",
    "convert",
    "mix",
    "export",
    "train",
    "predict",
    "validate",
    "jumpstart",
    "encode",
    "inspect",
    "doctor",
    "preview",
    "prompt",
)


def build(commands: tuple[str, ...] = COMMANDS) -> typer.Typer:
    """The command group with ``commands``. :func:`main` builds it with the one command it is
    asked for: building every command's options from its signature is 50-80 ms of each start-up,
    and importing every command module a few tens more."""
    import importlib

    group = typer.Typer(
        name="vla0-data",
        help="Turn robot recordings into VLA-0 training data, train on it, and check it.",
        no_args_is_help=True,
        pretty_exceptions_enable=False,
        # plain click help: rich-rendered help imports rich.markdown and typer.rich_utils, a third
        # of `--help`'s time
        rich_markup_mode=None,
    )
    for name in commands:
        function = getattr(importlib.import_module(f"vla0_data.cli.{name}"), name)
        group.command(epilog=epilog(name))(function)
    group.callback()(_root)
    return group


show_warnings_as_ours()  # for callers of main() in this process (tests)


def _version(value: bool) -> None:
    if value:
        out.print(f"vla0-data {__version__}")
        raise typer.Exit()


def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
) -> None:
    pass


@functools.cache
def _every_command() -> typer.Typer:
    return build()


def __getattr__(name: str) -> Any:
    """``app``: the group with every command, built on first use (PEP 562)."""
    if name == "app":
        return _every_command()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _group_for(argv: list[str]) -> typer.Typer:
    """The group with just the command ``argv`` names first; with every command for anything
    else (``--help``, ``--version``, a misspelt command, whose error lists them all)."""
    return build((argv[0],)) if argv and argv[0] in COMMANDS else _every_command()


def main() -> None:
    """The command line, parsed and run (the console script enters at :mod:`vla0_data.cli.entry`)."""
    _quiet_library_bars()
    try:
        _refuse_dash_outputs(sys.argv[1:])
        # click returns, not raises, an Exit's code in this mode
        rc = _group_for(sys.argv[1:])(standalone_mode=False)
        if rc == 130:  # the parser's own code for an interrupt it caught
            _fail("interrupted (SIGINT)", code=130)
        if isinstance(rc, int) and rc:
            sys.exit(rc)
    except Vla0Error as e:
        _fail(str(e))
    except OSError as e:  # read-only output, disk full, a file-size limit: the OS said no
        _fail(_os_error(e))
    except Terminated:
        _fail("terminated (SIGTERM)", code=143)
    except KeyboardInterrupt:
        _fail("interrupted (SIGINT)", code=130)
    except typer.Abort:
        _fail("aborted", code=130)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except Exception as e:  # click usage errors (typer may vendor click) and anything unforeseen
        if callable(getattr(e, "show", None)) and isinstance(getattr(e, "exit_code", None), int):
            _usage_error(e)
        if isinstance(e, ModuleNotFoundError) and (missing := missing_extra_message(e, _command_name())):
            _fail(missing)  # an optional dependency: name the extra that brings it
        if os.environ.get("VLA0_DEBUG"):
            raise
        _fail(f"internal error: {type(e).__name__}: {e} (set VLA0_DEBUG=1 for a traceback)", code=1)


def _quiet_library_bars() -> None:
    """Where stderr is a log, not a terminal, the Hugging Face libraries' own bars (a model's
    weights loading, a dataset's map) stay off: a log gets each redraw as a line, and the
    commands print their own progress lines there. Set before those libraries are imported
    (they read the variables once), and inherited by data-loader workers; a user's own
    setting is kept."""
    if not sys.stderr.isatty():  # a stream the process lacked is opened by the entry
        for variable in ("HF_HUB_DISABLE_PROGRESS_BARS", "HF_DATASETS_DISABLE_PROGRESS_BARS"):
            os.environ.setdefault(variable, "1")


# The options that name a file or folder a command writes.
OUTPUT_OPTIONS = ("--out", "--output", "-o", "--report", "--plot", "--suggest-pipeline")


def _refuse_dash_outputs(argv: list[str]) -> None:
    """``--out -`` would write a file or folder named ``-``: no command writes its output to
    standard output (``--json`` puts a command's report there)."""
    for k, flag in enumerate(argv):
        value = argv[k + 1] if k + 1 < len(argv) else ""
        name, eq, inline = flag.partition("=")
        given = inline if eq else value
        if name in OUTPUT_OPTIONS and given == "-":
            raise Vla0Error(
                f"{name} -: outputs are written to files and folders, not to standard output; "
                "give a name (--json prints a command's report on standard output)"
            )


def _usage_error(e: Any) -> None:
    """A usage error (a value that is not a number, a missing argument) as one line, like every
    other error, naming where the help is. Help shown for a bare command stays as it is."""
    if e.exit_code == 0 or type(e).__name__ == "NoArgsIsHelpError":
        e.show()
        sys.exit(e.exit_code)
    message = e.format_message() if callable(getattr(e, "format_message", None)) else str(e)
    ctx = getattr(e, "ctx", None)
    command = ctx.command_path if ctx is not None else "vla0-data"
    _fail(f"{' '.join(message.split())} (see {command} --help)", code=e.exit_code)


def _command_name() -> str | None:
    """The subcommand on the command line (its first word that is not an option)."""
    return next((a for a in sys.argv[1:] if not a.startswith("-")), None)


def _os_error(e: OSError) -> str:
    where = e.filename or (str(WRITING[-1]) if WRITING else None)
    what = e.strerror or str(e)
    if e.filename2:
        where = f"{e.filename} -> {e.filename2}"
    return f"{where}: {what}" if where else f"operating system error: {what}"


def _fail(message: str, code: int = 2) -> None:
    say(f"vla0-data: error: {message}")
    sys.exit(code)


if __name__ == "__main__":
    main()
