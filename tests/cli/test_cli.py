import json
import re
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data.errors import Vla0Error


def run(*args, cwd=None):
    return procs.run(
        [sys.executable, "-m", "vla0_data", *map(str, args)], capture_output=True, text=True, cwd=cwd
    )


def assert_one_line_error(proc, *fragments):
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr + proc.stdout
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("vla0-data: error: "), proc.stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])


def test_help_lists_commands():
    proc = run("--help")
    assert proc.returncode == 0
    listed = proc.stdout.split("Commands:")[1].split()
    for cmd in ("stats", "convert", "mix", "export", "train", "predict", "validate", "jumpstart"):
        assert cmd in listed
    for cmd in ("encode", "inspect", "doctor", "preview", "prompt"):
        assert cmd in listed


def test_every_command_module_is_in_the_group():
    """A module in cli/ with a command function of its name is registered (COMMANDS), so that
    neither --help nor a run of that command misses it."""
    from vla0_data.cli.app import COMMANDS

    helpers = {"__init__", "_shared", "_show", "app", "entry", "examples", "extras"}
    modules = {p.stem for p in (ROOT / "vla0_data/cli").glob("*.py")} - helpers
    assert set(COMMANDS) == modules


def test_a_command_imports_no_other_commands_module():
    """main() builds the group with the one command it is asked for: building every command's
    options costs 50-80 ms of every start-up."""
    code = (
        "import sys\n"
        "from vla0_data.cli.app import main\n"
        "sys.argv = ['vla0-data', 'prompt', '--help']\n"
        "try:\n"
        "    main()\n"
        "except SystemExit:\n"
        "    pass\n"
    )
    imported = procs.imported_after(code, ("vla0_data.cli",), cwd=ROOT)
    assert "vla0_data.cli.prompt" in imported
    others = {"vla0_data.cli.convert", "vla0_data.cli.export", "vla0_data.cli.train", "vla0_data.cli.stats"}
    assert others.isdisjoint(imported), imported


def test_a_misspelt_command_is_refused_naming_the_help():
    proc = run("convret", "bag")
    assert_one_line_error(proc, "No such command 'convret'", "Did you mean 'convert'?", "--help")


def test_a_local_run_reads_the_pipeline_spec_once(tmp_path):
    """The spec's [storage] is read only where a location is a URI: for local paths the spec is
    loaded (and checked against its schema) once, by the command itself."""
    from vla0_data.cli import _shared

    missing = tmp_path / "gone.toml"
    sources, qualify = _shared.locations(["a.bag", "b.mcap"], None, missing)
    assert sources == ["a.bag", "b.mcap"] and qualify("out") == "out"
    with pytest.raises(Vla0Error, match=re.escape(str(missing))):
        qualify("s3://bucket/out")  # a URI needs the spec's [storage], so it is read


def test_a_uri_takes_the_pipeline_specs_storage_endpoint(tmp_path):
    from vla0_data.cli import _shared

    spec = tmp_path / "p.toml"
    spec.write_text(
        (ROOT / "pipelines/so100_ros2.toml").read_text() + '\n[storage]\nendpoint = "http://127.0.0.1:9"\n'
    )
    (src,), qualify = _shared.locations(["s3://bucket/a.mcap"], None, spec)
    assert "127.0.0.1" in src and "127.0.0.1" in qualify("s3://bucket/out")
    assert qualify(str(tmp_path)) == str(tmp_path)


def test_stats_on_npy_and_parquet_and_merge(tmp_path):
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(300, 4)), rng.normal(size=(200, 4)) * 3
    np.save(tmp_path / "a.npy", a)
    pq.write_table(
        pa.table({"action": pa.FixedSizeListArray.from_arrays(pa.array(b.ravel()), 4)}),
        tmp_path / "b.parquet",
        row_group_size=37,
    )
    both = run(
        "stats", tmp_path / "a.npy", tmp_path / "b.parquet", "--out", tmp_path / "ab.json", "--quantiles"
    )
    assert both.returncode == 0, both.stderr
    doc = json.loads((tmp_path / "ab.json").read_text())
    full = np.concatenate([a, b])
    assert doc["count"] == 500
    assert doc["min"] == full.min(axis=0).tolist() and doc["max"] == full.max(axis=0).tolist()
    assert np.allclose(doc["std"], full.std(axis=0))
    assert run("stats", tmp_path / "a.npy", "--out", tmp_path / "a.json", "--quantiles").returncode == 0
    assert run("stats", tmp_path / "b.parquet", "--out", tmp_path / "b.json", "--quantiles").returncode == 0
    merged = run(
        "stats", "--merge", tmp_path / "a.json", "--merge", tmp_path / "b.json", "--out", tmp_path / "m.json"
    )
    assert merged.returncode == 0, merged.stderr
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["min"] == doc["min"] and m["max"] == doc["max"] and m["count"] == 500
    assert np.allclose(m["mean"], doc["mean"]) and m["quantile_sketch"] == doc["quantile_sketch"]


@pytest.mark.parametrize(
    ("setup", "args", "fragments"),
    [
        (None, ["stats", "missing.npy"], ["missing.npy", "no such file"]),
        ("nan", ["stats", "nan.npy"], ["nan.npy", "row 2, dimension 1"]),
        ("parquet", ["stats", "p.parquet", "--column", "act"], ["p.parquet", "no column 'act'", "action"]),
        ("txt", ["stats", "x.txt"], ["x.txt", "unsupported file type"]),
        ("badjson", ["stats", "--merge", "bad.json"], ["bad.json", "field 'count'"]),
        (None, ["stats"], ["no SOURCES"]),
        ("nan", ["stats", "nan.npy", "--names", "a"], ["1 names given for 2 dimensions"]),
    ],
)
def test_bad_input_is_one_clear_line(tmp_path, setup, args, fragments):
    if setup == "nan":
        x = np.zeros((4, 2))
        x[2, 1] = np.nan
        np.save(tmp_path / "nan.npy", x)
    elif setup == "parquet":
        pq.write_table(pa.table({"action": [[1.0, 2.0]]}), tmp_path / "p.parquet")
    elif setup == "txt":
        (tmp_path / "x.txt").write_text("1 2 3")
    elif setup == "badjson":
        (tmp_path / "bad.json").write_text(
            json.dumps(
                {"format": "vla0-data/stats", "version": 1, "names": ["a"], "count": -1}
                | {k: [0.0] for k in ("min", "max", "mean", "std")}
            )
        )
    assert_one_line_error(run(*args, cwd=tmp_path), *fragments)


def test_encode_preview_on_embedded_sample(tmp_path):
    sample = ROOT / "examples" / "data" / "sample_actions.parquet"
    assert run("stats", sample, "--out", tmp_path / "s.json").returncode == 0
    proc = run("encode", sample, "--stats", tmp_path / "s.json", "--horizon", "4", "--head", "1")
    assert proc.returncode == 0, proc.stderr
    assert "from 3 episode(s)" in proc.stdout and "24 integers" in proc.stdout.replace("\n", " ")


def test_prompt_command_prints_official_text():
    proc = run("prompt", "-H", "8", "-D", "7", "-B", "1000")
    assert proc.returncode == 0
    assert proc.stdout.strip().endswith("Provide only space separated numbers. Nothing else.")
    assert "56 integers (0-1000 each)" in proc.stdout


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (("prompt", "-H", "-1"), "'--horizon' / '-H': -1 is not in the range 1<=x<=512"),
        (("prompt", "-D", "0"), "'--dims' / '-D': 0 is not in the range 1<=x<=4096"),
        (
            ("prompt", "-B", "99999999999999999999"),
            "'--bins' / '-B': 99999999999999999999 is not in the range",
        ),
        (
            ("encode", "a.npy", "--stats", "s.json", "-H", "100000"),
            "'--horizon' / '-H': 100000 is not in the",
        ),
    ],
)
def test_prompt_and_encode_take_the_bounds_convert_takes(args, said):
    assert_one_line_error(run(*args), said)
