"""A new user's first hour, as a script or a CI log sees it: every command run as a subprocess
with its output piped."""

import json
import os
import sys
import textwrap
from pathlib import Path

import pytest

from tests import procs
from tests.cli.test_cli import assert_one_line_error
from tests.conftest import ROOT
from vla0_data.cli.examples import EXAMPLES
from vla0_data.sources.suggest import control_rate, suggest_spec
from vla0_data.testing import recordings
from vla0_data.testing.recordings import START_NS, SynthConfig, write_ros2_bag, write_ros2_messages

SMALL = SynthConfig(duration_s=1.0, image_size=(64, 48))
BLOCKER = """
import os, sys
_blocked = set(os.environ["VLA0_TEST_BLOCK"].split(","))
class _Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in _blocked:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, _Block())
"""


def run(*args, env=None, cwd=ROOT):
    return procs.run(
        [sys.executable, "-m", "vla0_data", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**os.environ, **(env or {})},
    )


@pytest.fixture
def without_train_extras(tmp_path):
    """An environment in which torch, transformers, trl and stable-baselines3 cannot be imported."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(textwrap.dedent(BLOCKER))
    return {
        "PYTHONPATH": os.pathsep.join([str(site), str(ROOT), os.environ.get("PYTHONPATH", "")]),
        "VLA0_TEST_BLOCK": "torch,transformers,trl,accelerate,peft,stable_baselines3,gymnasium",
    }


@pytest.mark.parametrize(
    "args",
    [
        ("train", "shards", "--out", "run"),
        ("predict", "run", "--shards", "shards"),
        ("jumpstart", "--steps", "8"),
    ],
)
def test_a_missing_extra_is_one_line_naming_it(args, tmp_path, without_train_extras):
    proc = run(*args, env=without_train_extras, cwd=tmp_path)
    assert_one_line_error(proc, f"vla0-data {args[0]}", "pip install 'vla0-data[train]'")
    assert "internal error" not in proc.stderr


def test_every_command_help_shows_an_example():
    from vla0_data.cli.app import COMMANDS

    assert set(EXAMPLES) == set(COMMANDS)
    listed = run("--help").stdout
    for command, example in EXAMPLES.items():
        assert command in listed
        proc = run(command, "--help")
        assert proc.returncode == 0, proc.stderr
        assert "Example:" in proc.stdout and example in proc.stdout, command
        assert example.split()[1] == command


def test_shell_completion_is_enabled():
    """The completion script, as `--install-completion` installs it (asked for by its
    environment variable: `--show-completion` guesses the shell from the parent processes)."""
    script = Path(sys.executable).with_name("vla0-data")
    env = {**os.environ, "_VLA0_DATA_COMPLETE": "source_bash"}
    proc = procs.run([script], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    complete = [ln for ln in proc.stdout.splitlines() if ln.startswith("complete ")]
    assert complete and complete[0].endswith(" vla0-data"), proc.stdout
    assert "--install-completion" in run("--help").stdout


@pytest.mark.parametrize("command", ["train", "convert", "export", "stats", "predict", "preview"])
def test_out_and_output_are_one_option(command):
    text = run(command, "--help").stdout
    assert "--out" in text and "--output" in text


def test_piped_tables_keep_long_topic_names(tmp_path):
    topic = "/robot/" + "very_long_namespace_segment/" * 4 + "joint_states"

    def messages(ts):
        out = recordings._ros_messages(SMALL, ts, ros1=False)
        return sorted(
            out + [(topic, t, ns + 1, msg) for name, t, ns, msg in out if name == "/follower/joint_states"],
            key=lambda m: m[2],
        )

    bag = write_ros2_messages(tmp_path / "bag", messages)
    proc = run("inspect", bag)
    assert proc.returncode == 0, proc.stderr
    assert len(topic) > 80
    assert any(topic in line for line in proc.stdout.splitlines()), proc.stdout
    assert "\x1b[" not in proc.stdout  # no colour codes in a log


def test_piped_progress_is_lines_on_stderr(tmp_path):
    bag = write_ros2_bag(tmp_path / "bag", SMALL)
    spec = ROOT / "pipelines" / "so100_ros2.toml"
    proc = run(
        "convert", bag, "-p", spec, "--out", tmp_path / "out", "-w", "1", env={"VLA0_PROGRESS_SECONDS": "0"}
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    assert any(ln.startswith("scan: 1/1") and "done in" in ln for ln in lines), proc.stderr
    assert any(ln.startswith("write: ") for ln in lines), proc.stderr
    assert "\r" not in proc.stderr and "\x1b[" not in proc.stderr


def test_stats_shows_progress(tmp_path):
    bag = write_ros2_bag(tmp_path / "bag", SMALL)
    spec = ROOT / "pipelines" / "so100_ros2.toml"
    proc = run("stats", bag, "-p", spec, "-w", "1", env={"VLA0_PROGRESS_SECONDS": "0"})
    assert proc.returncode == 0, proc.stderr
    assert "scan: 1/1" in proc.stderr


def test_a_spec_for_another_format_names_both(tmp_path):
    lerobot = ROOT / "examples" / "data" / "sim" / "lerobot"
    proc = run("convert", lerobot, "-p", ROOT / "pipelines" / "so100_ros2.toml", "--out", tmp_path / "o")
    assert_one_line_error(
        proc, str(lerobot), "'rosbag'", "'lerobot' (LeRobot datasets)", "format = 'lerobot'"
    )


def test_a_ros2_bag_folder_named_dot_bag(tmp_path):
    bag = write_ros2_bag(tmp_path / "run.bag", SMALL)
    assert bag.is_dir()
    proc = run("inspect", bag, "--json")
    assert proc.returncode == 0, proc.stderr
    assert "/follower/joint_states" in proc.stdout
    out = tmp_path / "shards"
    proc = run("convert", bag, "-p", ROOT / "pipelines" / "so100_ros2.toml", "--out", out, "-w", "1")
    assert proc.returncode == 0, proc.stderr
    assert (out / "manifest.json").is_file()
    assert not list(tmp_path.glob("vla0-ros2-*"))


@pytest.mark.parametrize(
    ("measured", "expected"),
    [(49.996, 50), (19.8, 20), (29.97, 30), (15.02, 15), (200.3, 200), (7.3, 7.3), (33.3, 33.3)],
)
def test_control_rate_is_the_rate_recorded_at(measured, expected):
    fps, why = control_rate(measured)
    assert fps == expected
    assert f"{measured:.6g}" in why


def test_suggestion_takes_the_recorded_rate_and_task(tmp_path):
    cfg = SynthConfig(duration_s=3.0, camera_hz=19.8, image_size=(64, 48), jitter_ms=0.5)

    def messages(ts):
        task = ts.types["std_msgs/msg/String"](data="stack the red block")
        return [
            ("/task", "std_msgs/msg/String", START_NS, task),
            *recordings._ros_messages(cfg, ts, ros1=False),
        ]

    bag = write_ros2_messages(tmp_path / "bag", messages)
    s = suggest_spec(bag)
    assert s.spec.fps == 20.0
    assert s.spec.task == "stack the red block"
    assert any("fps = 20" in n and "runs at 19.7" in n for n in s.notes), s.notes
    assert any("/task" in n for n in s.notes)


def test_suggestion_without_a_task_says_what_to_write(tmp_path):
    s = suggest_spec(write_ros2_bag(tmp_path / "bag", SMALL))
    assert s.spec.task == ""
    assert any('task = "..."' in n for n in s.notes)


def _with_one_bad_episode(tmp_path):
    """The embedded sample's LeRobot copy with episode 1's video pointing at a file that is not there."""
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    root = tmp_path / "ds"
    shutil.copytree(ROOT / "examples" / "data" / "sim" / "lerobot", root)
    meta = next((root / "meta" / "episodes").rglob("*.parquet"))
    table = pq.read_table(meta)
    col = "videos/observation.images.front/file_index"
    index = table.column_names.index(col)
    values = table.column(col).to_pylist()
    values[1] = 7
    pq.write_table(
        table.set_column(index, table.schema.field(index), pa.array(values, table.schema.field(index).type)),
        meta,
    )
    return root


def test_skip_bad_episodes_from_the_command_line(tmp_path):
    root = _with_one_bad_episode(tmp_path)
    refused = run("convert", root, "--out", tmp_path / "refused", "-w", "1")
    assert_one_line_error(refused, "is missing", "--skip-bad-episodes")
    flag = run("convert", root, "--out", tmp_path / "flag", "-w", "1", "--skip-bad-episodes")
    assert flag.returncode == 0, flag.stderr
    assert "skipped_problem" in flag.stdout
    # a spec that says only that keeps every other default the dataset gives
    spec = tmp_path / "lenient.toml"
    spec.write_text("strict = false\n")
    partial = run("convert", root, "-p", spec, "--out", tmp_path / "partial", "-w", "1")
    assert partial.returncode == 0, partial.stderr
    for shard in sorted((tmp_path / "flag").rglob("*.parquet")):
        assert (
            shard.read_bytes() == (tmp_path / "partial" / shard.relative_to(tmp_path / "flag")).read_bytes()
        )
    a, b = (json.loads((tmp_path / d / "manifest.json").read_text()) for d in ("flag", "partial"))
    assert a["config"] == b["config"] and a["counts"] == b["counts"]


def test_every_report_has_a_json_form(tmp_path):
    bag = ROOT / "examples" / "data" / "sim" / "ros2" / "episode_0"
    spec = ROOT / "pipelines" / "so100_ros2.toml"
    shards = tmp_path / "shards"
    common = ("-p", spec, "-w", "1")
    conv = run("convert", bag, *common, "--out", shards, "--image-size", "32x32", "--json")
    assert conv.returncode == 0, conv.stderr
    doc = json.loads(conv.stdout)
    manifest = json.loads((shards / "manifest.json").read_text())
    assert doc["splits"]["train"]["frames"] == manifest["counts"]["frames"]["train"]
    assert doc["up_to_date"] is False and doc["horizon"] == manifest["action"]["horizon"]
    stats = json.loads(run("stats", bag, *common, "--json").stdout)
    assert stats["stats"]["count"] == manifest["stats"]["count"]
    val = run("validate", shards, "--json")
    assert val.returncode == 0, val.stderr
    assert json.loads(val.stdout)["frames"] == manifest["counts"]["frames"]["train"]
    exp = run("export", bag, *common, "--out", tmp_path / "lerobot", "--video", "image", "--json")
    assert exp.returncode == 0, exp.stderr
    exported = json.loads(exp.stdout)
    info = json.loads((tmp_path / "lerobot" / "meta" / "info.json").read_text())
    assert exported["frames"] == info["total_frames"] and exported["episodes"] == 1


@pytest.mark.parametrize(
    "args",
    [
        ("convert", "rec", "--out", "-"),
        ("export", "rec", "--out=-"),
        ("stats", "rec", "-o", "-"),
        ("inspect", "rec", "--suggest-pipeline", "-"),
        ("validate", "shards", "--report", "-"),
    ],
)
def test_an_output_named_dash_is_refused(args, tmp_path):
    """No command writes its output to standard output: ``--out -`` would make a file named -."""
    r = run(*args, cwd=tmp_path)
    assert_one_line_error(r, "outputs are written to files and folders, not to standard output")
    assert list(tmp_path.iterdir()) == []


def test_an_output_file_named_as_a_folder_is_refused_and_nothing_is_left(tmp_path):
    bag = ROOT / "examples" / "data" / "sim" / "ros2" / "episode_0"
    spec = ROOT / "pipelines" / "so100_ros2.toml"
    shards = tmp_path / "shards"
    assert (
        run("convert", bag, "-p", spec, "-w", "1", "--out", shards, "--image-size", "32x32").returncode == 0
    )
    folder = tmp_path / "a folder"
    folder.mkdir()
    for args in (
        ("preview", shards, "--out", folder),
        ("stats", bag, "-p", spec, "-w", "1", "--out", folder),
        ("validate", shards, "--report", folder),
        ("validate", shards, "--plot", folder),
    ):
        r = run(*args)
        assert_one_line_error(r, f"{folder} is a folder; give the name of a file to write")
        assert list(folder.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == [
            "a folder",
            "shards",
        ]


def test_predict_refuses_what_it_can_before_the_weights_load(tmp_path):
    """Shards of another H, episodes the shards lack, an output that is a folder: each refused in
    one line before the model loads (the run folder here has no weights at all)."""
    import shutil

    bag = ROOT / "examples" / "data" / "sim" / "ros2" / "episode_0"
    spec = ROOT / "pipelines" / "so100_ros2.toml"
    shards = {}
    for h in (2, 3):
        shards[h] = tmp_path / f"h{h}"
        r = run("convert", bag, "-p", spec, "-w", "1", "-H", h, "--image-size", "32x32", "--out", shards[h])
        assert r.returncode == 0, r.stderr
    policy = tmp_path / "run"
    policy.mkdir()
    shutil.copy(shards[2] / "manifest.json", policy / "vla0_manifest.json")  # a run trained on h2
    r = run("predict", policy, "--shards", shards[3])
    assert_one_line_error(r, "H=3, D=6, the policy in", "was trained on H=2, D=6")
    r = run("predict", policy, "--shards", shards[2], "--episodes", "99")
    assert_one_line_error(r, "no episode [99]")
    r = run("predict", policy, "--shards", shards[2], "--out", tmp_path)
    assert_one_line_error(r, f"{tmp_path} is a folder; give the name of a file to write")


def test_an_output_folder_that_is_a_file_and_inputs_that_are_missing_are_named(tmp_path):
    bag = ROOT / "examples" / "data" / "sim" / "ros2" / "episode_0"
    spec = ROOT / "pipelines" / "so100_ros2.toml"
    afile = tmp_path / "afile"
    afile.write_text("mine")
    for command in ("convert", "export"):
        r = run(command, bag, "-p", spec, "-w", "1", "--out", afile)
        assert_one_line_error(r, f"{afile} is a file; give a folder to write into")
    assert afile.read_text() == "mine"
    for args in (("preview", tmp_path / "nope", "--out", tmp_path / "p.png"), ("inspect", tmp_path / "nope")):
        r = run(*args)
        assert_one_line_error(r, f"{tmp_path / 'nope'}: no such")


def test_a_suggested_spec_edited_since_is_never_replaced_without_overwrite(tmp_path):
    bag = ROOT / "examples" / "data" / "sim" / "ros2" / "episode_0"
    spec = tmp_path / "my_robot.toml"
    assert run("inspect", bag, "--suggest-pipeline", spec).returncode == 0
    assert run("inspect", bag, "--suggest-pipeline", spec).returncode == 0  # the same again: fine
    spec.write_text(spec.read_text().replace('task = ""', 'task = "pick up the cube"'))
    edited = spec.read_text()
    r = run("inspect", bag, "--suggest-pipeline", spec)
    assert_one_line_error(r, f"{spec} exists and holds another spec", "--overwrite")
    assert spec.read_text() == edited
    assert run("inspect", bag, "--suggest-pipeline", spec, "--overwrite").returncode == 0
    assert 'task = ""' in spec.read_text()


def test_an_action_file_that_is_no_plain_array_is_refused_without_advice_to_unpickle(tmp_path):
    import numpy as np

    (tmp_path / "noise.npy").write_bytes(bytes(range(100)))
    np.save(tmp_path / "objects.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    r = run("stats", tmp_path / "noise.npy", "--out", tmp_path / "s.json")
    assert_one_line_error(r, "noise.npy: not a .npy file (it does not start as one)")
    r = run("stats", tmp_path / "objects.npy", "--out", tmp_path / "s.json")
    assert_one_line_error(r, "objects.npy: not a readable .npy array: an array of Python objects")
    assert "allow_pickle" not in r.stderr and not (tmp_path / "s.json").exists()


def test_a_recording_given_twice_is_refused(tmp_path):
    bag = ROOT / "examples" / "data" / "sim" / "ros2" / "episode_0"
    spec = ROOT / "pipelines" / "so100_ros2.toml"
    for command in ("convert", "export", "stats"):
        r = run(command, bag, f"{bag}/", "-p", spec, "-w", "1", "--out", tmp_path / command)
        assert_one_line_error(r, f"{bag}/: given twice (as {bag} before)")
        assert not (tmp_path / command).exists()
