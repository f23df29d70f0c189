"""The documentation's pictures, made from the embedded sample: ``make pictures`` (``python
docs/pictures.py docs/img``). ``tests/test_pictures.py`` makes them again and compares them with
the committed PNGs, so they never show an older state of the toolkit.

Every picture is drawn by the toolkit's own commands (``vla0-data preview``, ``vla0-data
validate --plot``) or, for the diagram, by matplotlib from the boxes and arrows below, with fixed
sizes and fonts so that the same pinned versions draw the same pixels.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "examples/data/sim/ros2"
PIPELINE = ROOT / "pipelines/so100_ros2.toml"


def _vla0(*args: str | Path, cwd: Path) -> None:
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": path}
    r = subprocess.run(
        [sys.executable, "-m", "vla0_data", *map(str, args)], cwd=cwd, env=env, capture_output=True, text=True
    )
    if r.returncode != 0:
        raise SystemExit(f"vla0-data {' '.join(map(str, args))} failed ({r.returncode}):\n{r.stderr[-2000:]}")


def _shards(work: Path) -> Path:
    """Episode 0 of the sample, converted as ``make demo`` converts it (cached for the run)."""
    shards = work / "shards"
    if not (shards / "manifest.json").is_file():
        _vla0("convert", SAMPLE / "episode_0", "--pipeline", PIPELINE, "--out", shards, cwd=work)
    return shards


def preview(out: Path, work: Path) -> None:
    """Four rows spread over the split, with their masked input text."""
    _vla0("preview", _shards(work), "--out", out, "--n", "4", "--masked", cwd=work)


def validation(out: Path, work: Path) -> None:
    """The bins sweep's replay of episode 0 on the embedded arm."""
    _vla0(
        "validate", _shards(work), "--episodes", "0", "--bins-sweep", "250,1000,4000",
        "--report", work / "validation.json", "--plot", out, cwd=work,
    )  # fmt: skip


def doctor(out: Path, work: Path) -> None:
    """``vla0-data doctor`` on the sample's three episodes: motion, idle spans, camera freshness."""
    episodes = [SAMPLE / f"episode_{i}" for i in range(3)]
    _vla0("doctor", *episodes, "--pipeline", PIPELINE, "--plot", out, cwd=work)


# The design diagram: (label, x, y, width) of each box, and the arrows between boxes' labels.
BOXES = {
    "recordings": ("recordings\nMCAP · ROS 1/2 bags · LeRobot", 0.11, 0.78, 0.20),
    "sources": ("sources/\nread, align to the control rate", 0.11, 0.50, 0.20),
    "core": ("core/ (pure)\ncodec · stats · prompt · chunking\nmasking · ensemble · align", 0.50, 0.10, 0.30),
    "convert": ("convert\nshards + manifest", 0.375, 0.78, 0.14),
    "export": ("export\nLeRobot v3.0 dataset", 0.375, 0.50, 0.14),
    "stats": ("stats\nstats.json", 0.375, 0.28, 0.12),
    "train": ("train\ncollator · recipe → run folder", 0.62, 0.78, 0.20),
    "predict": ("predict · Vla0Policy\nconstrained decoding", 0.875, 0.78, 0.19),
    "validate": ("validate\nMuJoCo replay → report, plot", 0.66, 0.50, 0.20),
    "jumpstart": ("jumpstart\nthe policy as PPO's teacher", 0.875, 0.28, 0.19),
}
ARROWS = [
    ("recordings", "sources"),
    ("sources", "convert"),
    ("sources", "export"),
    ("sources", "stats"),
    ("convert", "train"),
    ("train", "predict"),
    ("convert", "validate"),
    ("predict", "validate"),
    ("predict", "jumpstart"),
]


def design(out: Path, work: Path) -> None:
    """What flows through the toolkit, and the pure core every stage uses."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyBboxPatch

    with plt.rc_context({"font.family": "DejaVu Sans", "font.size": 8.5}):
        fig = plt.figure(figsize=(9.6, 4.0), dpi=100)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.axis("off")
        height = 0.15
        for key, (label, x, y, w) in BOXES.items():
            colour = "#e8eef7" if key != "core" else "#f3ede0"
            ax.add_patch(
                FancyBboxPatch(
                    (x - w / 2, y - height / 2), w, height, boxstyle="round,pad=0.008",
                    facecolor=colour, edgecolor="#44546a", linewidth=1.0,
                )
            )  # fmt: skip
            ax.text(x, y, label, ha="center", va="center")
        for a, b in ARROWS:
            (_, xa, ya, wa), (_, xb, yb, wb) = BOXES[a], BOXES[b]
            start = (xa + wa / 2, ya) if abs(ya - yb) < 1e-9 or xb > xa + wa / 2 else (xa, ya - height / 2)
            end = (xb - wb / 2, yb) if start[0] < xb - wb / 2 else (xb, yb + height / 2)
            ax.annotate("", end, start, arrowprops={"arrowstyle": "-|>", "color": "#44546a", "lw": 1.0})
        ax.text(0.50, 0.215, "used by every stage", ha="center", va="center", style="italic", color="#6b5a32")
        fig.savefig(out, dpi=100)
        plt.close(fig)


# Each picture: its file under docs/img/ and the function that draws it there.
PICTURES: dict[str, Callable[[Path, Path], None]] = {
    "design.png": design,
    "preview.png": preview,
    "validation.png": validation,
    "doctor.png": doctor,
}


def make(out_dir: Path, names: list[str] | None = None) -> list[Path]:
    """Draw the pictures (all, or ``names``) into ``out_dir``; returns their paths."""
    out_dir = out_dir.resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    made = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names or list(PICTURES):
            PICTURES[name](out_dir / name, Path(tmp))
            made.append(out_dir / name)
    return made


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python docs/pictures.py", description=__doc__.splitlines()[0])
    ap.add_argument("out_dir", type=Path, nargs="?", default=ROOT / "docs/img")
    ap.add_argument("--only", choices=sorted(PICTURES), action="append")
    args = ap.parse_args(argv)
    for path in make(args.out_dir, args.only):
        print(f"wrote {path} ({path.stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
