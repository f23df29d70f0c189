"""The validation plot: original vs decoded joint trajectories and the end-effector error over time."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any


def plot_validation(data: dict[str, Any], joint_names: list[str], path: str | os.PathLike[str]) -> Path:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        from vla0_data.errors import Vla0Error

        raise Vla0Error("--plot needs matplotlib: pip install 'vla0-data[sim]'") from None
    ref = data["ref"]
    n = len(joint_names)
    cols = 3
    rows = (n + cols - 1) // cols + 1
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.6 * rows), squeeze=False)
    best = min(data["decoded"])  # the coarsest B shows the largest difference
    t = range(len(ref.joints))
    for k, name in enumerate(joint_names):
        ax = axes[k // cols][k % cols]
        ax.plot(t, ref.joints[:, k], label="original", lw=1.6)
        ax.plot(t, data["decoded"][best].joints[:, k], label=f"decoded B={best}", lw=1.0, ls="--")
        if "predicted" in data:
            ax.plot(t, data["predicted"].joints[:, k], label="predicted", lw=1.0, ls=":")
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
    for k in range(n, (rows - 1) * cols):
        axes[k // cols][k % cols].axis("off")
    axes[0][0].legend(fontsize=7)
    gs = axes[-1][0].get_gridspec()
    for ax in axes[-1]:
        ax.remove()
    ax = fig.add_subplot(gs[-1, :])
    for key, ee in sorted(data["ee"].items(), key=lambda kv: (isinstance(kv[0], str), str(kv[0]).zfill(9))):
        ax.plot(range(len(ee)), ee, label=f"B={key}" if key != "predicted" else "predicted", lw=1.0)
    ax.set_ylabel("end-effector error (mm)", fontsize=8)
    ax.set_xlabel("control step", fontsize=8)
    ax.set_yscale("symlog", linthresh=0.01)
    ax.legend(fontsize=7, ncol=4)
    fig.suptitle(f"episode {data['episode']}: replay of original vs decoded actions", fontsize=10)
    fig.tight_layout()
    from vla0_data.io.durable import written

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with written(path) as tmp:  # the name asked for, whatever its suffix
            fig.savefig(tmp, dpi=90, format="png")
    finally:
        plt.close(fig)
    return path
