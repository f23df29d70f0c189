"""``validate --predictions``: every prediction must name a frame that exists.

A prediction file is read as records (episode, frame, text) and matched to the validated
episodes' frames. A record naming an (episode, frame) they do not have is *unknown*; a second
record for one (episode, frame) is *duplicated*; a frame of a predicted episode that no record
names is *missing* (it is replayed from an empty string, which does not decode, so it counts
against ``--max-undecoded-share`` too). Unknown or duplicated records fail the verdict and are
counted in the report's ``prediction_frames``; records of episodes left out with ``--episodes``
are not looked at.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from vla0_data.errors import Vla0Error


class _Episode(Protocol):
    episode: int
    frames: np.ndarray


@dataclass(frozen=True)
class Record:
    episode: int
    frame: int | None  # None: a plain-text line, the next frame of the episode in order
    text: str
    line: int = 0  # in the file, from 1


@dataclass(frozen=True)
class PredictionFrames:
    """The predictions matched to the validated frames, and what did not match."""

    texts: dict[int, list[str]]  # episode -> one string per frame, in frame order ("" if missing)
    unknown: int
    duplicated: int
    missing: int
    examples: tuple[str, ...]  # the first few unknown or duplicated, named
    held: tuple[int, ...] = ()  # the episodes the file holds predictions of

    @property
    def passed(self) -> bool:
        return not self.unknown and not self.duplicated

    def apply(self, report: dict[str, Any]) -> dict[str, Any]:
        """``report`` (validate's) with the counts, failed if any record was unknown or duplicated."""
        out = dict(report)
        out["prediction_frames"] = {
            "unknown": self.unknown,
            "duplicated": self.duplicated,
            "missing": self.missing,
            "pass": self.passed,
        }
        if not self.passed:
            named = f" ({'; '.join(self.examples)})" if self.examples else ""
            out["passed"] = False
            out["failures"] = [
                *report["failures"],
                f"predictions: {self.unknown} name a frame the validated episodes do not have and "
                f"{self.duplicated} repeat a frame already predicted{named}",
            ]
        return out


def read_records(path: str | os.PathLike[str]) -> list[Record]:
    """JSON lines (``schemas/predictions.schema.json``), or plain text: one string per line."""
    from vla0_data.io.jsonfile import parse_json, read_text
    from vla0_data.io.schemas import validate as check_schema

    p = Path(path)
    lines = read_text(p, "predictions file").splitlines()
    if not (lines and lines[0].lstrip().startswith("{")):
        return [Record(-1, None, text, n) for n, text in enumerate(lines, 1)]
    records = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        d = parse_json(line, f"{p}:{n}")
        check_schema(d, "predictions", f"{p}:{n}")
        records.append(Record(d["episode"], d["frame"], d["text"], n))
    return records


def match_frames(
    path: str | os.PathLike[str], episodes: Sequence[_Episode], chosen: bool = False
) -> PredictionFrames:
    """The predictions in ``path`` matched to ``episodes``' frames. ``chosen``: the episodes were
    picked (``--episodes``), so records of others are left out rather than unknown. Plain-text
    predictions belong to the first episode, line by line."""
    records = read_records(path)
    if not episodes:
        raise Vla0Error(f"{path}: no episode to match the predictions to")
    if records and records[0].frame is None:
        first = episodes[0]
        records = [
            Record(first.episode, int(first.frames[k]) if k < len(first.frames) else -1 - k, r.text, r.line)
            for k, r in enumerate(records)
        ]
    frames = {int(e.episode): {int(f): k for k, f in enumerate(e.frames)} for e in episodes}
    got: dict[int, dict[int, str]] = {}
    unknown = duplicated = 0
    examples: list[str] = []
    for r in records:
        if r.episode not in frames:
            if chosen:
                continue
            unknown += 1
            examples.append(f"episode {r.episode} is not validated")
        elif r.frame not in frames[r.episode]:
            unknown += 1
            examples.append(f"episode {r.episode} has no frame {r.frame}")
        elif r.frame in got.setdefault(r.episode, {}):
            duplicated += 1
            examples.append(f"episode {r.episode} frame {r.frame} twice")
        else:
            got[r.episode][r.frame] = r.text
    texts = {e: [have.get(f, "") for f in frames[e]] for e, have in got.items() if have}
    missing = sum(len(frames[e]) - len(have) for e, have in got.items() if have)
    held = tuple(sorted({r.episode for r in records}))
    return PredictionFrames(texts, unknown, duplicated, missing, tuple(examples[:3]), held)
