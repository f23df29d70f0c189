"""The package's layers: a package imports only packages of lower layers (never one of its own
layer, never one above), read from the source by ``tools/import_graph.py``. A new package must
be given a layer here."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
import import_graph

# Lowest first. Packages of one layer are siblings: none imports another.
LAYERS: list[set[str]] = [
    {"errors", "_version"},
    {"core"},  # pure: no I/O
    {"storage"},  # where bytes live: local paths and object stores (URIs), the commit protocol
    {"io"},  # files, schemas, arrow
    {"config", "sim", "models"},  # the spec dataclasses; the simulated arm; model families
    {"sources"},  # recordings: the format registry and its readers
    {"shards"},  # the shard format and manifest
    {"curate", "mixture"},  # doctor's detectors, [filter] and task maps; shard folders as one stream
    {"runner"},  # the process/Ray engine, the scan and checks every job starts with
    {"convert", "export", "stats"},  # the jobs over recordings
    {"train"},
    {"validate", "jumpstart"},  # validate runs a trained policy; jumpstart is RL over one
    {"testing"},  # fixtures that write recordings (export writes a LeRobot dataset)
    {"cli"},
    {"__main__", "vla0_data"},  # the entry point and the package's lazy facade
]
RANK = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def violations(g: dict[str, set[str]]) -> list[str]:
    out = [f"{a}: not in a layer (give it one in tests/test_layering.py)" for a in g if a not in RANK]
    for a, targets in g.items():
        for b in targets:
            if a in RANK and b in RANK and RANK[b] >= RANK[a]:
                where = "its own layer" if RANK[a] == RANK[b] else "a higher layer"
                out.append(f"{a} imports {b}, of {where}")
    return sorted(out)


def test_no_import_runs_up_or_across_a_layer():
    assert violations(import_graph.graph(import_graph.collect())) == []


def test_export_and_convert_are_siblings_over_the_runner():
    g = import_graph.graph(import_graph.collect())
    for job in ("convert", "export", "stats"):
        assert "runner" in g[job]
        assert not g[job] & {"convert", "export", "stats"}


def test_an_upward_or_sideways_import_is_found(tmp_path):
    """The check can fail: a package whose low layer imports a higher one, at the top, inside a
    function, relatively and under TYPE_CHECKING."""
    pkg = tmp_path / "vla0_data"
    for sub in ("core", "sources", "convert", "export"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "core" / "a.py").write_text("def f():\n    from vla0_data.sources import x\n")
    (pkg / "sources" / "x.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from vla0_data.convert import y\n"
    )
    (pkg / "convert" / "y.py").write_text("from ..export import z\n")
    (pkg / "export" / "z.py").write_text("import os\n")
    imports = import_graph.collect(pkg)
    assert violations(import_graph.graph(imports)) == [
        "convert imports export, of its own layer",
        "core imports sources, of a higher layer",
        "sources imports convert, of a higher layer",
    ]
    assert "convert" not in import_graph.graph(imports, runtime=True)["sources"]


def test_the_drawing_leaves_out_only_implied_edges():
    g = {"cli": {"convert", "core"}, "convert": {"core"}, "core": set(), "io": set()}
    assert import_graph.reduce(g) == {"cli": {"convert"}, "convert": {"core"}, "core": set(), "io": set()}


@pytest.mark.parametrize("form", ["--mermaid", "--dot"])
def test_the_script_draws_the_graph(form):
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "import_graph.py"), form],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    edge = "convert --> runner" if form == "--mermaid" else '"convert" -> "runner";'
    assert f"    {edge}" in proc.stdout.splitlines()


def test_the_architecture_page_shows_the_graph_as_it_is():
    """docs/architecture.md carries the mermaid diagram the script prints (rerun it when the
    graph changes: python tools/import_graph.py --mermaid --runtime --reduce)."""
    page = (ROOT / "docs" / "architecture.md").read_text()
    drawn = import_graph.mermaid(
        import_graph.reduce(import_graph.graph(import_graph.collect(), runtime=True))
    )
    assert f"```mermaid\n{drawn}```" in page
