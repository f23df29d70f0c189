"""LeRobot datasets, v2.0/v2.1 and v3.0, read from disk without lerobot.

``layout`` (where a dataset keeps its files: named path constants and the checked templates of
``info.json``), ``meta_v2`` / ``meta_v3`` (each version's task and episode metadata, to one
``meta.EpisodeMeta``), ``recording`` (the dataset: its problems, streams and episodes),
``episode`` (one episode's rows and camera frames).
"""

from vla0_data.sources.lerobot.recording import LeRobotRecording

__all__ = ["LeRobotRecording"]
