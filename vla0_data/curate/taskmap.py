"""Task maps: a CSV or JSON file giving episodes (by id) or whole sources an instruction.

CSV: two columns, ``key,task`` (a first row ``episode,task``, ``source,task`` or ``key,task`` is
a header). JSON: an object ``{"ep3": "pick up the cube", "day1.bag": "open the drawer"}``
(``schemas/task_map.schema.json``). An episode id wins over its source's entry.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from vla0_data.curate.ids import check_episodes, check_keys, parse_episode, source_of
from vla0_data.errors import CurationError


@dataclass(frozen=True)
class TaskMap:
    path: str
    entries: tuple[tuple[str, str], ...]

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> TaskMap:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise CurationError(f"{p}: no such task map") from None
        except (OSError, UnicodeDecodeError) as e:
            raise CurationError(f"{p}: task map not readable: {e}") from None
        if p.suffix.lower() == ".json":
            try:
                doc = json.loads(text)
            except json.JSONDecodeError as e:
                raise CurationError(f"{p}: not valid JSON: {e}") from None
            from vla0_data.io.schemas import validate

            validate(doc, "task_map", str(p))
            entries = tuple((str(k), str(v)) for k, v in doc.items())
        else:
            rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
            if rows and rows[0][0].strip().lower() in ("episode", "source", "key"):
                rows = rows[1:]
            for n, r in enumerate(rows, 1):
                if len(r) != 2:
                    raise CurationError(f"{p}: row {n}: expected two columns (key, task), got {len(r)}")
            entries = tuple((r[0].strip(), r[1].strip()) for r in rows)
        keys = [k for k, _ in entries]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise CurationError(f"{p}: key {dup[0]!r} given more than once")
        return cls(str(p), entries)

    def check_sources(self, names: Sequence[str], paths: Sequence[str]) -> None:
        check_keys([k for k, _ in self.entries], names, paths, f"task map {self.path}", sources_ok=True)

    def check_episodes(self, names: Sequence[str], counts: Sequence[int]) -> None:
        check_episodes([k for k, _ in self.entries], names, counts, f"task map {self.path}")

    def lookup(self, names: Sequence[str], paths: Sequence[str], source: int, local: int) -> str | None:
        """The instruction for episode ``local`` of source ``source``, or None if not mapped."""
        whole = None
        for key, text in self.entries:
            if parse_episode(key, names) == (source, local):
                return text
            if source_of(key, names, paths) == source:
                whole = text
        return whole
