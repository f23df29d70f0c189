"""Flipped bytes in a recording whose format carries checksums (MCAP chunk CRCs) are found: the
recording is refused in one line naming it, never converted with altered images."""

from __future__ import annotations

import pytest

from tests.cli.test_bad_input import read_all
from vla0_data import Vla0Error
from vla0_data.config.pipeline import CameraSpec, PipelineSpec, VectorSpec
from vla0_data.testing.recordings import SynthConfig, write_foxglove_mcap

CFG = SynthConfig(duration_s=1.5, image_size=(96, 72))
SPEC = PipelineSpec(
    fps=10.0,
    cameras=(CameraSpec("front", "/camera/front"),),
    state=VectorSpec("/joints", kind="fields", paths=("positions",)),
)


def flip(path, at):
    b = bytearray(path.read_bytes())
    b[int(len(b) * at)] ^= 0x01
    path.write_bytes(bytes(b))


@pytest.mark.parametrize("at", [0.3, 0.5, 0.7])
@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_a_flipped_bit_in_an_mcap_chunk_is_found(tmp_path, compression, at):
    path = write_foxglove_mcap(tmp_path / "rec.mcap", CFG, compression=compression)
    read_all(path, SPEC)  # sound as written
    flip(path, at)
    with pytest.raises(Vla0Error) as e:
        read_all(path, SPEC)
    msg = str(e.value)
    assert str(path) in msg and "\n" not in msg, msg
    if compression == "none":  # only the CRC can tell (zstd may notice on its own)
        assert "damaged MCAP data: crc validation failed in Chunk" in msg, msg
