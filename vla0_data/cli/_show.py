"""What the commands print: lines and tables on stdout, notes and errors on stderr.

At a terminal, rich draws the tables and styles the labels. Anywhere else (a file, a pipe, a CI
log) a table is plain text in aligned columns at its full width, and a line is printed as it is:
there rich's import and first table cost about 0.1 s of a command that takes one or two, its box
drawing is noise to grep and diff, and nothing needs a style. Text is never read as rich markup,
at a terminal either: a topic, path or task with brackets in it is printed as it is.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any, Literal

Justify = Literal["left", "right"]


@dataclass
class Table:
    """A titled table of text cells, drawn by :data:`out` for where stdout goes."""

    title: str | None = None
    columns: list[tuple[str, Justify]] = field(default_factory=list)
    rows: list[tuple[str, ...]] = field(default_factory=list)

    def add_column(self, header: str, justify: Justify = "left") -> None:
        self.columns.append((header, justify))

    def add_row(self, *cells: object) -> None:
        self.rows.append(tuple(" ".join(str(c).split("\n")) for c in cells))

    def plain(self) -> str:
        """The title, the header, a rule under it and the rows, in columns two spaces apart."""
        lines = [[h for h, _ in self.columns], *self.rows]
        widths = [max(len(r[i]) if i < len(r) else 0 for r in lines) for i in range(len(self.columns))]
        header, *rows = (
            "  ".join(
                (c.rjust(w) if j == "right" else c.ljust(w))
                for c, w, (_, j) in zip(r, widths, self.columns, strict=False)
            ).rstrip()
            for r in lines
        )
        rule = "  ".join("-" * w for w in widths)
        return "\n".join([*([self.title] if self.title else []), header, rule, *rows])

    def rich(self) -> Any:
        from rich.table import Table as RichTable
        from rich.text import Text

        t = RichTable(title=Text(self.title) if self.title else None)
        for header, justify in self.columns:
            t.add_column(header, justify=justify)
        for row in self.rows:
            t.add_row(*(Text(c) for c in row))
        return t


class Out:
    """stdout, looked up at each call (a test's runner replaces it): rich's console at a terminal,
    made on first use; plain ``print`` anywhere else."""

    def __init__(self) -> None:
        self._console: Any = None

    def print(
        self, obj: Table | str = "", *, label: str | None = None, style: str = "bold", **rich: Any
    ) -> None:
        """``obj``, after ``label: `` where one is given (styled at a terminal). ``rich`` options
        (``highlight=False``) apply at a terminal only."""
        if not sys.stdout.isatty():
            text = obj.plain() if isinstance(obj, Table) else str(obj)
            print(f"{label}: {text}" if label else text, flush=True)
            return
        from rich.text import Text

        if self._console is None:
            from rich.console import Console

            self._console = Console()
        if isinstance(obj, Table):
            self._console.print(obj.rich(), **rich)
        elif label:
            self._console.print(Text.assemble((label, style), ": ", obj), **rich)
        else:
            self._console.print(obj, **{"markup": False, **rich})


out = Out()


def say(text: str) -> None:
    """A line on stderr, as it is (no markup, no wrapping)."""
    print(text, file=sys.stderr, flush=True)
