"""The benchmarks (``make bench``) import and find what they read; their numbers are not tested."""

import sys

import pytest

from tests import procs
from tests.conftest import ROOT


def test_benchmarks_import_and_find_their_inputs():
    from benchmarks import __main__ as bench
    from benchmarks import convert

    assert set(bench.SECTIONS) == {
        "codec",
        "sources",
        "convert",
        "export",
        "storage",
        "cluster",
        "doctor",
        "train",
        "mixture",
        "jumpstart",
    }
    assert convert.ROOT == ROOT and convert._spec().fps == 30.0
    r = procs.run([sys.executable, "-m", "benchmarks", "--help"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and "--only" in r.stdout


def test_a_run_refreshes_its_own_rows_of_the_documented_table(tmp_path):
    from benchmarks import report
    from benchmarks.timing import Row

    doc = tmp_path / "benchmarks.md"
    committed = (ROOT / "docs/benchmarks.md").read_text()
    doc.write_text(committed)
    report.refresh(doc, [], "make bench", "2027-01-01", 4)
    assert doc.read_text() == committed  # nothing measured, nothing changed
    rows = [
        Row("codec encode", 30.0, 1.0, "chunks/s", 20, "a note | with a bar"),
        Row("new row", 1, 2, "x", 1),
    ]
    report.refresh(doc, rows, "python -m benchmarks --only codec", "2027-01-01", 4)
    text = doc.read_text()
    table = text[text.index(report.BEGIN) : text.index(report.END)].splitlines()
    codec = [line for line in table if line.startswith("| codec encode |")]
    assert codec == [
        "| codec encode | 30.00x | ≥ 20x | yes | 2027-01-01, 4 CPUs, `python -m benchmarks --only codec` "
        "| a note / with a bar |"
    ]
    assert table[-1].startswith("| new row | 0.50x | ≥ 1x | no | 2027-01-01, 4 CPUs")
    assert [line for line in table if line.startswith("| codec decode |")] == [
        line for line in committed.splitlines() if line.startswith("| codec decode |")
    ]

    def around(t: str) -> tuple[str, str]:
        return t[: t.index(report.BEGIN)], t[t.index(report.END) :]

    assert around(text) == around(committed)  # the text around the table is left as it is
    doc.write_text("# no table here\n")
    with pytest.raises(SystemExit, match="no generated table"):
        report.refresh(doc, rows, "make bench", "2027-01-01", 4)


def test_the_benchmarks_time_the_package_byte_compiled_as_pip_installs_it(tmp_path):
    import importlib.util

    from benchmarks.__main__ import byte_compile

    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    for f in ("__init__.py", "a.py", "sub/__init__.py", "sub/b.py"):
        (pkg / f).write_text("X = 1\n")
    byte_compile(pkg)
    for f in ("__init__.py", "a.py", "sub/__init__.py", "sub/b.py"):
        assert (pkg / importlib.util.cache_from_source(f)).is_file(), f
    (pkg / "bad.py").write_text("def (\n")
    with pytest.raises(SystemExit, match="pkg: a module does not compile"):
        byte_compile(pkg)


def test_a_target_above_the_ceiling_measured_beside_it_asks_a_share_of_that_ceiling():
    from benchmarks.timing import CEILING_SHARE, reachable_target

    assert reachable_target(0.9, 0.93) == (0.9, "")  # reachable: kept as asked
    target, why = reachable_target(5.0, 2.88)
    assert target == round(CEILING_SHARE * 2.88, 2) and target < 2.88
    assert "5x asked lies above it" in why


def test_the_expected_speedup_shares_each_phase_among_no_more_workers_than_it_has_tasks():
    from benchmarks.convert import expected_speedup

    phases = {"scan": (2.0, 8), "parts": (6.0, 3)}  # 9 s on one CPU, 1 of them serial
    assert expected_speedup(1.0, phases, 1) == 1.0
    assert expected_speedup(1.0, phases, 2) == 9.0 / (1.0 + 1.0 + 3.0)
    assert expected_speedup(1.0, phases, 64) == 9.0 / (1.0 + 2.0 / 8 + 6.0 / 3)


def test_each_section_starts_with_the_garbage_before_it_collected_and_the_rest_frozen():
    import gc
    import weakref

    from benchmarks.__main__ import settle_heap

    class Node:
        pass

    cycle = Node()
    cycle.me = cycle
    gone = weakref.ref(cycle)
    del cycle
    frozen = gc.get_freeze_count()
    try:
        settle_heap()
        assert gone() is None  # the cycle a section before left was collected
        assert gc.get_freeze_count() > frozen
    finally:
        gc.unfreeze()
