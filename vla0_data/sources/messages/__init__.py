"""Episodes from message recordings (ROS bags, MCAP), aligned onto the control-rate timeline.

Two passes, so memory stays flat however long the recording is:

1. *Plan* (``planning``): read the numeric topics (decoded to small vectors) and only the
   timestamps of the camera topics; split episodes, build the tick timeline, align every stream
   and decide which ticks survive, counting every drop by stream and reason.
2. *Frames* (``episode``): stream the camera topics again and decode only the images a kept
   frame uses, each once, emitting frames in order as soon as every camera's image is in.

``recording`` is the file itself: its streams, and its episodes planned.
"""

from vla0_data.sources.messages.episode import EpisodePlan, MessageEpisode
from vla0_data.sources.messages.recording import MessageRecording

__all__ = ["EpisodePlan", "MessageEpisode", "MessageRecording"]
