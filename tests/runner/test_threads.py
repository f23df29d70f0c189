"""A command imports on its main thread only: two threads importing modules of one package at
once can find it half-initialised (importlib raises ``KeyError`` for the package), so what a
pool's worker sends back is unpickled on the thread that waits for it, and the command's own
threads import nothing."""

from __future__ import annotations

import shutil
import threading

import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.errors import Vla0Error
from vla0_data.runner.engine import new_pool, run_chained
from vla0_data.runner.scan import windows_for
from vla0_data.sources import detect_format
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0)

# The threads that unpickled a _Traced (in this process: the test's side of the pool).
UNPICKLED_ON: list[str] = []


def _unpickled(value: int) -> _Traced:
    UNPICKLED_ON.append(threading.current_thread().name)
    return _Traced(value)


class _Traced:
    """A result that notes the thread unpickling it, as importing its class's module would."""

    def __init__(self, value: int) -> None:
        self.value = value

    def __reduce__(self):
        return _unpickled, (self.value,)


def _noted_error(message: str) -> _TracedError:
    UNPICKLED_ON.append(threading.current_thread().name)
    return _TracedError(message)


class _TracedError(Vla0Error):
    def __reduce__(self):
        return _noted_error, (str(self),)


def traced(x: int) -> _Traced:
    return _Traced(x)


def raise_traced(x: int) -> None:
    raise _TracedError(f"bad task {x}")


def test_results_and_errors_are_unpickled_on_the_thread_that_waits():
    pool = new_pool(2)
    try:
        UNPICKLED_ON.clear()
        out = run_chained(
            traced, list(range(6)), lambda i, r: (), None, workers=2, pool=pool, first_here=False
        )
        assert [r.value for r in out] == list(range(6))
        assert UNPICKLED_ON == ["MainThread"] * 6  # not the pool's manager thread
        UNPICKLED_ON.clear()
        with pytest.raises(_TracedError, match="bad task 0") as e:
            run_chained(raise_traced, [0], lambda i, r: (), None, workers=2, pool=pool, first_here=False)
        assert UNPICKLED_ON == ["MainThread"]
        assert "in raise_traced" in str(e.value.__cause__)  # the worker's traceback, kept
    finally:
        pool.shutdown()


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    root = tmp_path_factory.mktemp("threads")
    long = write_ros2_bag(root / "long", SynthConfig(duration_s=60.0, image_size=(320, 240)))
    assert windows_for(str(long), detect_format(long), 2) > 1  # scanned in windows, by the workers
    short = write_ros2_bag(root / "short", SynthConfig(duration_s=3.0))
    spec = root / "spec.toml"
    SPEC.save(spec)
    copies = {
        f"{k}-again": shutil.copytree(v, root / f"{k}-again") for k, v in (("long", long), ("short", short))
    }
    return {"long": long, "short": short, "spec": spec, **copies}


@pytest.mark.slow
@pytest.mark.parametrize(
    "command,sources,workers",
    [
        ("convert", ["long", "long-again"], 2),
        ("convert", ["short", "short-again"], 2),
        ("export", ["long", "short"], 2),
        ("export", ["short"], 1),
    ],
    ids=["convert-windows", "convert", "export", "export-1-worker"],
)
def test_the_command_imports_on_its_main_thread_only(recordings, tmp_path, command, sources, workers):
    args = [command, *(recordings[s] for s in sources), "-p", recordings["spec"], "--out", tmp_path / "out"]
    assert procs.imported_off_the_main_thread([*args, "--workers", str(workers)]) == ""
