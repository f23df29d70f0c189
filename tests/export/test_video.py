"""The video encoder's footprint on the machine: no thread of ours keeps a real-time policy."""

from __future__ import annotations

import os
import threading

import numpy as np

from vla0_data.export.video import VideoEncoder, VideoSettings, ordinary_scheduling


def _real_time_threads() -> list[int]:
    out = []
    for name in os.listdir("/proc/self/task"):
        try:
            if os.sched_getscheduler(int(name)) in (os.SCHED_FIFO, os.SCHED_RR):
                out.append(int(name))
        except OSError:  # ended since the listing
            continue
    return out


def test_an_av1_encoder_leaves_no_thread_of_this_process_real_time(tmp_path):
    """Run as root, SVT-AV1 makes its threads and the one that opens it SCHED_FIFO at priority
    99, ahead of every ordinary thread on the machine (the other workers included): the encoder
    lowers them once it is open, and they stay lowered to the end."""
    enc = VideoEncoder(tmp_path / "v.mp4", 30.0, (96, 64), VideoSettings.lerobot("libsvtav1"))
    frames = (np.random.default_rng(0).random((20, 64, 96, 3)) * 255).astype(np.uint8)
    enc.add(0, frames[0])
    assert _real_time_threads() == []
    for i, f in enumerate(frames[1:], 1):
        enc.add(i, f)
    enc.close()
    assert _real_time_threads() == []


def test_a_real_time_thread_is_lowered_to_the_ordinary_policy():
    ordinary_scheduling()  # what earlier tests of this process left
    started, stop = threading.Event(), threading.Event()
    tids: list[int] = []

    def wait() -> None:
        tids.append(threading.get_native_id())
        started.set()
        stop.wait()

    t = threading.Thread(target=wait)
    t.start()
    started.wait()
    try:
        try:
            os.sched_setscheduler(tids[0], os.SCHED_FIFO, os.sched_param(1))
            made = 1
        except PermissionError:  # neither root nor CAP_SYS_NICE: no thread can be real-time here
            made = 0
        assert ordinary_scheduling() == made
        assert os.sched_getscheduler(tids[0]) == os.SCHED_OTHER
        assert ordinary_scheduling() == 0
    finally:
        stop.set()
        t.join()
