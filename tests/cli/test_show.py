"""What the commands print: plain aligned text where stdout is not a terminal (and no rich
imported), rich's tables at a terminal; text never read as markup in either."""

from __future__ import annotations

import io
import re
import subprocess
import sys

from tests.conftest import ROOT
from vla0_data.cli._show import Table, out, say


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def table() -> Table:
    t = Table(title="/out [state]: 8x7 actions")
    t.add_column("split")
    t.add_column("frames", justify="right")
    t.add_row("train", 900)
    t.add_row("[bold]val[/bold]", "12\n3")
    return t


def test_a_table_is_plain_aligned_text_where_stdout_is_no_terminal(capsys):
    out.print(table())
    out.print("[red]kept[/red] as it is", label="note")
    assert capsys.readouterr().out.splitlines() == [
        "/out [state]: 8x7 actions",
        "split             frames",
        "----------------  ------",
        "train                900",
        "[bold]val[/bold]    12 3",
        "note: [red]kept[/red] as it is",
    ]


def test_at_a_terminal_rich_draws_it_and_reads_no_markup(monkeypatch):
    screen = Terminal()
    monkeypatch.setattr(sys, "stdout", screen)
    monkeypatch.setattr(out, "_console", None)
    monkeypatch.setenv("COLUMNS", "120")
    out.print(table())
    out.print("[red]kept[/red]", label="note")
    out.print("a [path] with brackets")
    styled = screen.getvalue()
    drawn = re.sub(r"\x1b\[[0-9;]*m", "", styled)  # rich's highlighting, around the text
    assert "┃" in drawn and "split" in drawn  # rich's box
    kept = ("/out [state]: 8x7 actions", "[bold]val[/bold]", "[red]kept[/red]", "a [path] with brackets")
    for text in kept:
        assert text in drawn
    assert "\x1b[1mnote\x1b[0m" in styled  # the label, bold


def test_say_writes_a_line_on_stderr_as_it_is(capsys):
    say("vla0-data: error: [x] :cat: stays")
    assert capsys.readouterr().err == "vla0-data: error: [x] :cat: stays\n"


def test_a_piped_command_imports_no_rich():
    code = (
        "import sys\n"
        "sys.argv = ['vla0-data', 'inspect', 'examples/data/sim/ros2/episode_0']\n"
        "from vla0_data.cli.app import main\n"
        "try:\n"
        "    main()\n"
        "finally:\n"
        "    print('rich imported' if 'rich' in sys.modules else 'no rich', file=sys.stderr)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert "/camera/front/image/compressed" in done.stdout and "┃" not in done.stdout
    assert done.stderr.strip().endswith("no rich"), done.stderr
