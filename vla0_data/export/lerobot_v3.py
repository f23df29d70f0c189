"""The LeRobot v3.0 layout: the first export target (:class:`LeRobotV3`, see
:mod:`vla0_data.export.target`), what lerobot (0.4 and later) loads.

The target answers ``export``'s questions before the scan (options, encoder, whether a folder
holds a dataset) without importing pyarrow or PyAV; its writer
(:mod:`vla0_data.export.lerobot_v3_writer`) is imported when the dataset is assembled.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vla0_data.errors import Vla0Error
from vla0_data.export.target import DatasetShape
from vla0_data.export.video import VideoSettings, available_encoder
from vla0_data.io.jsonfile import read_json
from vla0_data.sources.lerobot.layout import INFO

if TYPE_CHECKING:
    from vla0_data.config.pipeline import PipelineSpec
    from vla0_data.export.lerobot_v3_writer import DatasetWriter
    from vla0_data.export.run import ExportOptions

CODEBASE_VERSION = "v3.0"
STATS = "meta/stats.json"
REPORT = "meta/vla0_export.json"  # export's own report: what was read and dropped


class LeRobotV3:
    """The LeRobot v3.0 target: what lerobot (0.4 and later) loads."""

    name = "lerobot_v3"
    report_path = REPORT

    def check(self, spec: PipelineSpec, options: ExportOptions) -> None:
        if abs(spec.fps - round(spec.fps)) > 1e-9:
            raise Vla0Error(f"LeRobot datasets have a whole-number fps; got --fps {spec.fps:g}")

    def video(self, options: ExportOptions) -> VideoSettings | None:
        if options.video == "image":
            return None
        return VideoSettings.lerobot(available_encoder(options.video), options.crf)

    def camera_key(self, camera: str) -> str:
        return f"observation.images.{camera}"

    def holds_dataset(self, out: Path) -> bool:
        return (out / INFO).exists()

    def owns(self, name: str) -> bool:
        return name in ("meta", "data", "videos", "README.md")

    def card(self, out: Path, report: Mapping[str, Any]) -> str:
        from vla0_data.export.card import lerobot_card

        return lerobot_card(read_json(out / INFO), read_json(out / STATS), report)

    def begin(self, out: Path, shape: DatasetShape, options: ExportOptions) -> DatasetWriter:
        from vla0_data.export.lerobot_v3_writer import DatasetWriter, Layout

        layout = Layout(
            fps=round(shape.fps),
            robot_type=shape.robot_type,
            action_names=shape.action_names,
            state_names=shape.state_names,
            cameras=shape.cameras,
            video=shape.video,
            data_files_size_in_mb=options.data_files_size_in_mb,
            video_files_size_in_mb=options.video_files_size_in_mb,
        )
        return DatasetWriter(out, layout)


LEROBOT_V3 = LeRobotV3()
