"""A camera published both as still images and as a compressed video stream of the same frames
is one camera: the suggestion keeps the images (each decodes on its own) and says what it left."""

from vla0_data.sources import open_recording
from vla0_data.sources.model import StreamInfo
from vla0_data.sources.suggest import distinct_cameras, suggest_spec
from vla0_data.testing.recordings import SynthConfig, write_foxglove_mcap


def _stream(name, type_, count=90, start=0, end=3_000_000_000, rate=30.0):
    return StreamInfo(name, type_, count, rate, start, end, "camera")


def test_a_video_twin_of_an_image_stream_is_left_out():
    img = _stream("/cam/image", "foxglove.CompressedImage")
    vid = _stream("/cam/video", "foxglove.CompressedVideo", count=90, start=1_000_000)
    other = _stream("/wrist/video", "foxglove.CompressedVideo", count=45, rate=15.0)
    kept, twins = distinct_cameras([img, vid, other])
    assert kept == [img, other] and twins == [("/cam/video", "/cam/image")]
    # a video with no image twin, and two image streams, are all kept
    assert distinct_cameras([vid])[0] == [vid]
    img2 = _stream("/cam2/image", "sensor_msgs/msg/CompressedImage")
    assert distinct_cameras([img, img2]) == ([img, img2], [])


def test_suggestion_picks_one_of_the_same_camera_twice(tmp_path):
    cfg = SynthConfig(duration_s=2.0, image_size=(64, 48))
    path = write_foxglove_mcap(tmp_path / "twice.mcap", cfg, also_video=True)
    rec = open_recording(path)
    try:
        cams = [s.name for s in rec.streams() if s.role == "camera"]
    finally:
        rec.close()
    assert sorted(cams) == ["/camera/front", "/camera/front/video"]
    s = suggest_spec(path)
    assert [c.topic for c in s.spec.cameras] == ["/camera/front"]
    assert any("/camera/front/video left out" in n and "same camera as /camera/front" in n for n in s.notes)
