"""Small timing helpers shared by the benchmark sections."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

# Python that prints this process's peak resident memory in MB, for a benchmark's subprocess to
# end with. /proc's VmHWM, not getrusage's ru_maxrss: Linux carries ru_maxrss over from the
# parent a subprocess was forked from, so a child of a large benchmark process reports the
# parent's peak (every memory row read the same until this was found).
PRINT_PEAK_MB = (
    "print(int(next(l for l in open('/proc/self/status') if l.startswith('VmHWM')).split()[1]) / 1024)"
)


# Where a target lies above a ceiling measured in the same run (what the interpreter and the
# libraries allow), the row asks this share of that ceiling instead: the share the conversion
# rows ask of their limit.
CEILING_SHARE = 0.8


def reachable_target(target: float, ceiling: float) -> tuple[float, str]:
    """``target``, or ``CEILING_SHARE`` of ``ceiling`` where ``target`` lies above it; and a note
    saying which."""
    if target <= ceiling:
        return target, ""
    why = f"the {target:g}x asked lies above it, so the target is {CEILING_SHARE:g} of it"
    return round(CEILING_SHARE * ceiling, 2), why


@dataclass(frozen=True)
class Row:
    """One benchmark line: ours against a baseline on the same work, higher ratio is better."""

    name: str
    ours: float
    baseline: float
    unit: str
    target: float
    note: str = ""

    @property
    def ratio(self) -> float:
        return self.ours / self.baseline if self.baseline else float("nan")

    @property
    def meets(self) -> bool:
        return self.ratio >= self.target


def best_of(
    fn: Callable[[], object], repeat: int = 3, clock: Callable[[], float] = time.perf_counter
) -> float:
    """Fastest time of ``repeat`` calls (the least disturbed by other load): wall time, or with
    ``clock=time.process_time`` this process's CPU time."""
    best = float("inf")
    for _ in range(repeat):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def best_of_pair(
    ours: Callable[[], object], baseline: Callable[[], object], repeat: int = 5
) -> tuple[float, float]:
    """Fastest wall times of both, timed alternately so that both meet the same disturbances."""
    best = [float("inf"), float("inf")]
    for _ in range(repeat):
        for i, fn in enumerate((ours, baseline)):
            t0 = time.perf_counter()
            fn()
            best[i] = min(best[i], time.perf_counter() - t0)
    return best[0], best[1]


def best_in_turn(sides: dict[str, Callable[[int], object]], rounds: int) -> dict[str, float]:
    """Each side's fastest wall time over ``rounds`` rounds, every side timed in turn in each
    (and called with the round's number), so that all meet the same disturbances."""
    best = dict.fromkeys(sides, float("inf"))
    for k in range(rounds):
        for name, fn in sides.items():
            t0 = time.perf_counter()
            fn(k)
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def markdown(rows: list[Row]) -> str:
    lines = [
        "| benchmark | ours | baseline | unit | ratio | target | met | note |",
        "|---|---:|---:|---|---:|---:|:-:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.name} | {r.ours:,.1f} | {r.baseline:,.1f} | {r.unit} | {r.ratio:.2f}x | "
            f">= {r.target:g}x | {'yes' if r.meets else 'NO'} | {r.note} |"
        )
    return "\n".join(lines)
