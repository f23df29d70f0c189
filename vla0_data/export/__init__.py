"""Recordings out as datasets other tools train on: ``lerobot_v3`` writes LeRobot v3.0.

The names below load :mod:`vla0_data.export.run` on first use, not with the package: an export's
workers import :mod:`vla0_data.export.episode` alone, and the run's planning, checks and writers
would be tens of milliseconds of every worker's start."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vla0_data.export.run import ExportOptions, ExportResult, export

__all__ = ["ExportOptions", "ExportResult", "export"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from vla0_data.export import run

        return getattr(run, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
