"""Progress of a two-stage run (:func:`~vla0_data.runner.engine.run_chained`): sources scanned,
then the second stage's tasks done out of those planned so far, reported to one callback."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

Progress = Callable[[str, int, int], None]  # (phase, done, total)


@dataclass
class ChainProgress:
    """Counts for ``run_chained``'s ``on_first``/``on_then``, reported as ``("scan", scanned,
    sources)`` and ``(then, done, planned)``; tasks a resumed run already holds count as done."""

    progress: Progress | None
    sources: int
    then: str  # the second stage's phase name
    scanned: int = 0
    planned: int = 0  # second-stage tasks, those already done included
    resumed: int = 0  # of which a previous run had done
    written: int = 0  # of which this run did

    def plan(self, tasks: int, resumed: int = 0) -> None:
        self.planned += tasks
        self.resumed += resumed

    def scanned_one(self, _: int) -> None:
        self.scanned += 1
        if self.progress:
            self.progress("scan", self.scanned, self.sources)

    def did_one(self) -> None:
        self.written += 1
        if self.progress:
            self.progress(self.then, self.resumed + self.written, self.planned)
