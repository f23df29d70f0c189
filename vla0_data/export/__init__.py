"""Recordings out as datasets other tools train on: ``lerobot_v3`` writes LeRobot v3.0."""

from vla0_data.export.run import ExportOptions, ExportResult, export

__all__ = ["ExportOptions", "ExportResult", "export"]
