"""The benchmarks (``make bench``) import and find what they read; their numbers are not tested."""

import sys

from tests import procs
from tests.conftest import ROOT


def test_benchmarks_import_and_find_their_inputs():
    from benchmarks import __main__ as bench
    from benchmarks import convert

    assert set(bench.SECTIONS) == {"codec", "sources", "convert", "export", "train", "mixture", "jumpstart"}
    assert convert.ROOT == ROOT and convert._spec().fps == 30.0
    r = procs.run([sys.executable, "-m", "benchmarks", "--help"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and "--only" in r.stdout
