"""The doctor picture: per episode, motion over time with the idle spans shaded, camera
freshness (frames since its picture last changed), and the clock offset of each stream."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from vla0_data.curate.idle import spans
from vla0_data.curate.report import DoctorReport

MAX_EPISODES = 6


def plot_doctor(report: DoctorReport, path: str | os.PathLike[str], max_episodes: int = MAX_EPISODES) -> Path:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        from vla0_data.errors import Vla0Error

        raise Vla0Error("--plot needs matplotlib: pip install 'vla0-data[sim]'") from None
    eps = report.episodes[:max_episodes]
    rows = max(len(eps), 1)
    fig, axes = plt.subplots(rows, 3, figsize=(12, 2.1 * rows + 0.5), squeeze=False)
    for r, ep in enumerate(eps):
        ax_m, ax_c, ax_k = axes[r]
        t = np.arange(ep.frames)
        ax_m.plot(t, ep.motion, lw=0.9, color="tab:blue")
        for a, b in spans(ep.idle_action):
            ax_m.axvspan(a, b, color="tab:orange", alpha=0.3, lw=0)
        ax_m.set_ylabel(ep.id, fontsize=8)
        ax_m.set_title(
            f"action motion (share of range); idle shaded: {int(ep.idle_action.sum())} frames", fontsize=8
        )
        for cam, stale in ep.stale.items():
            ax_c.plot(t, stale, lw=0.9, label=f"{cam} ({int(ep.frozen[cam].sum())} frozen)")
        if ep.stale:
            ax_c.legend(fontsize=7, loc="upper left")
        ax_c.set_title("camera freshness: frames since the picture changed", fontsize=8)
        shown = False
        for s in report.streams:
            if s.source == ep.source and len(s.offsets):
                ax_k.plot(
                    s.offsets[:, 0], s.offsets[:, 1], lw=0.9, label=f"{s.topic} ({s.clock.drift_ms:+.1f} ms)"
                )
                shown = True
        if ep.frame_clock is not None:
            ax_k.text(
                0.02,
                0.5,
                f"timestamp - frame_index/fps: drift {ep.frame_clock.drift_ms:+.2f} ms",
                transform=ax_k.transAxes,
                fontsize=7,
            )
        if shown:
            ax_k.legend(fontsize=6, loc="upper left")
        ax_k.set_title("clock offset: header stamp - log time (ms) over the recording (s)", fontsize=8)
        for ax in (ax_m, ax_c, ax_k):
            ax.tick_params(labelsize=7)
    if not eps:
        for ax in axes[0]:
            ax.axis("off")
    s = report.summary()
    fig.suptitle(
        f"vla0-data doctor: {s['episodes']} episode(s), {s['frames']} frames, "
        f"{s['idle_action_frames']} idle, {s['frozen_frames']} frozen",
        fontsize=10,
    )
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=60, format="png")
    plt.close(fig)
    from PIL import Image

    buf.seek(0)  # a 64-colour palette: a few lines on white need no more, at a third of the bytes
    from vla0_data.io.durable import written

    with written(out) as tmp:
        Image.open(buf).convert("RGB").quantize(64).save(tmp, format="PNG", optimize=True)
    return out
