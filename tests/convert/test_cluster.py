"""``--engine ray --ray-address``: convert, stats and export join a running multi-node Ray cluster
(a head and two worker nodes on this machine), write the same bytes as the local engine, survive
the loss of a worker node mid-run, and leave the cluster as they found it: running, with nothing
of theirs on it."""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
from vla0_data.io.durable import temp_path
from vla0_data.runner.scan import scan_task
from vla0_data.testing.recordings import SynthConfig, write_ros1_bag, write_ros2_bag

pytest.importorskip("ray")  # the ray extra, which make test installs

SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0, val_fraction=0.25)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster():
    from vla0_data.testing.ray_cluster import local_cluster

    with local_cluster(worker_nodes=2, cpus_per_node=1, object_store_mb=80) as c:
        yield c
    assert not c.pids(), "a process of the cluster outlived its teardown"


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """Three recordings of 20 s at 15 fps: 9 parts of 128 frames, enough work left after the
    first part for a node to be lost mid-run."""
    root = tmp_path_factory.mktemp("rec")
    out = []
    for i in range(3):
        cfg = SynthConfig(duration_s=20.0, image_size=(96, 72), seed=i)
        out.append(
            write_ros2_bag(root / f"ep{i}", cfg) if i != 1 else write_ros1_bag(root / f"ep{i}.bag", cfg)
        )
    spec = root / "spec.toml"
    SPEC.save(spec)
    return [str(p) for p in out], spec


@pytest.fixture(scope="module")
def local(sources, tmp_path_factory):
    return convert(sources[0], SPEC, tmp_path_factory.mktemp("local") / "out", workers=1).out_dir


@pytest.fixture(scope="module")
def heavy(tmp_path_factory):
    """(sources, their local conversion) with frames that take long enough to write that a node
    lost after the first part lands on a running task, however fast the machine: 320x240 images,
    three recordings of 30 s at 15 fps, 12 parts."""
    root = tmp_path_factory.mktemp("heavy")
    paths = [
        str(write_ros2_bag(root / f"ep{i}", SynthConfig(duration_s=30.0, image_size=(320, 240), seed=i)))
        for i in range(3)
    ]
    spec = root / "spec.toml"
    SPEC.save(spec)
    return (paths, spec), convert(paths, SPEC, root / "local", workers=1).out_dir


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _cli(*args: str, env: dict[str, str], timeout: float = 300) -> subprocess.CompletedProcess:
    return procs.run(
        [sys.executable, "-m", "vla0_data", *args], capture_output=True, text=True, env=env, timeout=timeout
    )


def _convert_cmd(sources, out: Path, *extra: str) -> list[str]:
    srcs, spec = sources
    return ["convert", *srcs, "-p", str(spec), "--out", str(out), "--engine", "ray", *extra]


def _nothing_left(cluster, timeout: float = 60) -> None:
    """Every job of the cluster ended, no actor or placement group, every CPU free again."""
    state = cluster.state()
    deadline = time.monotonic() + timeout
    while True:
        jobs = state.job_table()
        free = state.available_resources().get("CPU", 0)
        if all(j["IsDead"] for j in jobs) and free == state.cluster_resources().get("CPU"):
            break
        assert time.monotonic() < deadline, (jobs, state.available_resources())
        time.sleep(0.2)
    assert jobs, "no driver ever joined the cluster"
    assert state.actor_table(None) == {}
    assert state.placement_group_table() == {}


def _start(cmd: list[str], env: dict[str, str], paused: bool = False) -> subprocess.Popen:
    """``vla0-data CMD`` in a session of its own; ``paused``: it stops after its first part, which
    it says on its stdout (:func:`tests.procs.wait_for_the_mark`)."""
    return subprocess.Popen(
        procs.paused_after_first_part(cmd) if paused else [sys.executable, "-m", "vla0_data", *cmd],
        stdout=subprocess.PIPE if paused else subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )


def _busiest(nodes: list) -> tuple[object, bool]:
    """The worker node whose processes (its raylet and the workers under it) use the most CPU
    over a moment, and whether it was busy (a quarter of a CPU or more: running a task, where an
    idle node's loss would retry nothing)."""
    import psutil

    def cpu(node) -> float:
        total = 0.0
        for _, popen in node.live_processes():
            with contextlib.suppress(psutil.Error):
                p = psutil.Process(popen.pid)
                for q in [p, *p.children(recursive=True)]:
                    with contextlib.suppress(psutil.Error):
                        t = q.cpu_times()
                        total += t.user + t.system
        return total

    window = 0.2
    first = [cpu(n) for n in nodes]
    time.sleep(window)
    used = [cpu(n) - a for n, a in zip(nodes, first, strict=True)]
    most = max(used)
    return nodes[used.index(most)], most >= window / 4


def _wait_for_a_part(out: Path, proc: subprocess.Popen, timeout: float = 180) -> None:
    deadline = time.monotonic() + timeout
    while not list((out / ".work").glob("ep-*.json")):
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else proc.returncode
        assert time.monotonic() < deadline, "no part written"
        time.sleep(0.02)


def test_tasks_carry_locations_and_plans_never_frames(sources):
    """What a scan returns to the driver and a write task takes back to a worker is the episode's
    plan (its actions and where its messages lie), a small fraction of the recording's bytes."""
    src = sources[0][0]
    size = sum(p.stat().st_size for p in Path(src).rglob("*") if p.is_file())
    ((_, episode),) = scan_task((src, SPEC))
    assert episode.recording is None  # no open file travels
    assert len(pickle.dumps(episode)) < size / 10


def test_a_ray_client_address_writes_the_local_bytes(cluster, sources, local, tmp_path):
    """Ray Client's server on the head (Ray 2.61, grpcio 1.86) fails now and then to start the
    per-driver server it forks (a gRPC epoll error in that process, in its own log): the command
    then stops with one line and exit 2, and a rerun, which resumes, is what a user does."""
    out = tmp_path / "client"
    for _ in range(3):
        res = _cli(*_convert_cmd(sources, out, "--ray-address", cluster.client_address), env=cluster.env)
        if res.returncode == 0:
            break
        assert res.returncode == 2, res.stderr
        assert (
            "cannot join the cluster (Initialization failure from server"
            in res.stderr.strip().splitlines()[-1]
        )
    assert res.returncode == 0, res.stderr
    assert _files(out) == _files(local)
    assert cluster.cluster.remaining_processes_alive()
    _nothing_left(cluster)


def test_a_joined_run_writes_the_local_bytes_and_leaves_the_cluster_running(
    cluster, sources, local, tmp_path
):
    out = tmp_path / "joined"
    res = _cli(*_convert_cmd(sources, out, "--ray-address", cluster.address), env=cluster.env)
    assert res.returncode == 0, res.stderr
    assert f"engine ray (the cluster at {cluster.address})" in res.stdout
    assert "INFO" not in res.stderr, res.stderr  # Ray's "Connecting to existing Ray cluster" left out
    assert _files(out) == _files(local)
    assert cluster.cluster.remaining_processes_alive()  # no node process was ended by the run
    _nothing_left(cluster)


def test_recordings_scanned_in_windows_on_the_cluster_write_the_local_bytes(
    cluster, sources, local, tmp_path, monkeypatch
):
    from vla0_data.runner import scan

    monkeypatch.setattr(scan, "WINDOW_BYTES", 64 << 10)
    assert scan.windows_for(sources[0][0], "rosbag", 2) > 1
    out = convert(
        sources[0], SPEC, tmp_path / "windows", workers=2, engine="ray", ray_address=cluster.address
    )
    assert _files(out.out_dir) == _files(local)
    _nothing_left(cluster)


def test_stats_and_export_join_by_ray_address_environment(cluster, sources, tmp_path):
    srcs, spec = sources
    env = {**cluster.env, "RAY_ADDRESS": cluster.address}
    runs = {}
    for engine in ("local", "ray"):
        e = env if engine == "ray" else cluster.env
        stats = _cli(
            "stats",
            *srcs,
            "-p",
            str(spec),
            "--engine",
            engine,
            "--out",
            str(tmp_path / f"{engine}.json"),
            env=e,
        )
        assert stats.returncode == 0, stats.stderr
        export = _cli(
            "export",
            srcs[0],
            "-p",
            str(spec),
            "--out",
            str(tmp_path / engine),
            "--video",
            "image",
            "--engine",
            engine,
            "-w",
            "1",
            env=e,
        )
        assert export.returncode == 0, export.stderr
        if engine == "ray":  # the cluster's CPUs ran it, whatever -w said, and both are said so
            assert f"engine ray (the cluster at {cluster.address})" in export.stdout, export.stdout
            assert "--workers 1 has no effect on the cluster at" in export.stderr, export.stderr
        runs[engine] = ((tmp_path / f"{engine}.json").read_bytes(), _files(tmp_path / engine))
    assert runs["ray"] == runs["local"]
    assert cluster.cluster.remaining_processes_alive()
    _nothing_left(cluster)


def test_a_driver_killed_mid_run_leaves_the_cluster_running_and_the_rerun_resumes(
    cluster, sources, local, tmp_path
):
    """The reaper that ends a local Ray with its driver is never started for a joined cluster:
    it would kill every process of the cluster's session, which on this machine is all of it."""
    out = tmp_path / "killed"
    procs.kill_9_after_first_part(
        _convert_cmd(sources, out, "--ray-address", cluster.address), env=cluster.env
    )
    assert list((out / ".work").glob("ep-*.json")) and not (out / "manifest.json").exists()
    time.sleep(1)  # what a reaper would have killed by now
    assert cluster.cluster.remaining_processes_alive()
    _nothing_left(cluster)  # the dead driver's job is ended by the cluster, its tasks with it
    res = _cli(*_convert_cmd(sources, out, "--ray-address", cluster.address), env=cluster.env)
    assert res.returncode == 0, res.stderr
    assert "resumed:" in res.stdout
    assert _files(out) == _files(local)


def _reaper_of(driver: subprocess.Popen, timeout: float = 120) -> tuple[int, str]:
    """(pid, Ray session folder) of the reaper a driver started for its local Ray."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert driver.poll() is None, driver.stderr.read() if driver.stderr else driver.returncode
        for entry in filter(str.isdigit, os.listdir("/proc")):
            try:
                argv = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"vla0_data.runner._reaper" in argv and str(driver.pid).encode() in argv:
                return int(entry), argv[argv.index(str(driver.pid).encode()) + 1].decode()
        time.sleep(0.05)
    raise AssertionError("the driver started no reaper for its local Ray")


def test_a_local_ray_the_driver_started_ends_with_it(cluster, sources, tmp_path):
    """The other side of the distinction: without an address the driver starts its own Ray (not
    joining the cluster this machine runs, the module's), and when it is killed, the reaper it
    started ends every process of that Ray."""
    from vla0_data.runner._reaper import holders

    out = tmp_path / "own"
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["RAY_raylet_start_wait_time_s"] = "300"  # Ray's 60 s is short on a loaded 2-core machine
    # paused after its first part, so its Ray is running when it is killed
    proc = _start(_convert_cmd(sources, out, "-w", "2"), env, paused=True)
    session = None
    try:
        reaper, session = _reaper_of(proc)
        assert session != cluster.session
        procs.wait_for_the_mark(proc)
        assert holders(session), "the local Ray runs"
        os.kill(proc.pid, signal.SIGKILL)  # the driver alone: its Ray is the reaper's to end
        proc.wait(timeout=60)
        deadline = time.monotonic() + 60
        while holders(session) or Path(f"/proc/{reaper}").exists():
            assert time.monotonic() < deadline, f"left behind: {holders(session)}"
            time.sleep(0.2)
    finally:
        procs.kill_group(proc.pid)
        for pid in holders(session) if session else ():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def test_refusals_are_one_line(cluster, sources, tmp_path):
    # a port with nothing behind it: refused at once, not after Ray's minutes of retries
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    for extra, message in (
        (["--ray-address", f"127.0.0.1:{port}"], f"ray address 127.0.0.1:{port}: cannot join the cluster"),
        (["--engine", "local", "--ray-address", cluster.address], "needs --engine ray"),
    ):
        start = time.monotonic()
        res = _cli(*_convert_cmd(sources, tmp_path / "o", *extra), env=cluster.env, timeout=120)
        assert res.returncode == 2, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], res.stderr
        assert time.monotonic() - start < 60
    assert not (tmp_path / "o" / "manifest.json").exists()


def test_a_worker_node_lost_mid_run_is_retried_and_the_bytes_are_the_same(cluster, heavy, tmp_path):
    """Runs last: it takes worker nodes away from the module's cluster. The node lost is one that
    is running a task (its processes busy on a CPU at that moment), so its task can only be done
    by Ray running it again elsewhere; the run must finish with the local engine's bytes. A loss
    can still land between two of the node's tasks, so the run is tried up to three times, a
    fresh node added each time, until Ray has recorded a retried task (its workers report task
    events once a second) or the lost node was busy."""

    def retries() -> int:
        return sum(1 for e in cluster.state()._get_all_task_events() if e.attempt_number >= 1)

    sources, local = heavy
    before, retried = retries(), False
    for attempt in range(3):
        assert len(cluster.workers) == 2
        out = tmp_path / f"lost{attempt}"
        proc = _start(_convert_cmd(sources, out, "--ray-address", cluster.address), cluster.env)
        try:
            _wait_for_a_part(out, proc)
            assert not (out / "manifest.json").exists()
            lost, busy = _busiest(cluster.workers)
            cluster.workers.remove(lost)
            cluster.cluster.remove_node(lost, allow_graceful=False)
            _, err = proc.communicate(timeout=300)
        finally:
            procs.kill_group(proc.pid)
        assert proc.returncode == 0, err
        assert _files(out) == _files(local)
        deadline = time.monotonic() + 10
        while not (retried := retries() > before) and time.monotonic() < deadline:
            time.sleep(0.5)
        if retried or busy:
            break
        cluster.workers.append(
            cluster.cluster.add_node(node_ip_address="127.0.0.1", object_store_memory=80 * 2**20, num_cpus=1)
        )
        cluster.cluster.wait_for_nodes()
    assert retried or busy, "no node was lost mid-task in three runs: every loss landed between tasks"
    _nothing_left(cluster)


def test_what_a_lost_shard_attempt_left_is_removed(sources, local, tmp_path, monkeypatch):
    """A shard task whose node is lost mid-write leaves its temporary file beside the shards;
    its retry writes the shard whole, and the run removes the leftover."""
    import vla0_data.convert.run as run

    real = run.run_tasks

    def losing_one(fn, jobs, *args, **kwargs):
        job = jobs[0]
        stale = temp_path(Path(job.out_dir) / job.path).with_name(f".{Path(job.path).name}.lost-node.7.tmp")
        stale.parent.mkdir(parents=True, exist_ok=True)
        stale.write_bytes(b"half a shard")
        return real(fn, jobs, *args, **kwargs)

    monkeypatch.setattr(run, "run_tasks", losing_one)
    out = convert(sources[0], SPEC, tmp_path / "out", workers=1).out_dir
    assert _files(out) == _files(local)


def _gcs_address(_: int) -> str:
    import ray

    return str(ray.get_runtime_context().gcs_address)


def test_a_process_on_a_local_ray_of_its_own_joins_the_address_it_is_given_next(
    cluster, sources, local, tmp_path
):
    """A Python caller that ran on a Ray of its own (no address), then names a cluster: that
    Ray is ended and the run joins the cluster, rather than running where it was."""
    from vla0_data.runner.engine import ray_engine, run_tasks

    own = run_tasks(_gcs_address, [0], "ray", 2)[0]
    with ray_engine("ray", 2, cluster.address):
        joined = run_tasks(_gcs_address, [0], "ray", 2)[0]
    assert own != joined == cluster.address
    run_tasks(_gcs_address, [0], "ray", 2)  # a Ray of its own again
    out = convert(sources[0], SPEC, tmp_path / "o", workers=2, engine="ray", ray_address=cluster.address)
    assert _files(out.out_dir) == _files(local)


def test_an_address_beside_the_callers_own_ray_elsewhere_is_refused(cluster):
    """A Ray the caller initialised is used as it is; naming another cluster beside it is a
    one-line refusal, not a run on the wrong cluster."""
    import ray

    from vla0_data.errors import Vla0Error
    from vla0_data.runner.engine import ray_engine, run_tasks

    ray.shutdown()
    ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        mine = str(ray.get_runtime_context().gcs_address)
        refused = pytest.raises(Vla0Error, match=f"already connected to the Ray cluster at {mine}")
        with refused, ray_engine("ray", 1, cluster.address):
            pass
        with ray_engine("ray", 1, mine):
            assert run_tasks(_gcs_address, [0], "ray", 1) == [mine]
        assert ray.is_initialized()  # the caller's, left as it is
    finally:
        ray.shutdown()


def test_joining_a_cluster_without_a_cpu_is_said(tmp_path):
    """Every task asks for a CPU: on a cluster with none (a head started with --num-cpus=0, no
    worker node yet) the run would wait without a word."""
    from vla0_data.errors import Vla0Warning
    from vla0_data.runner.engine import ray_engine
    from vla0_data.testing.ray_cluster import local_cluster

    with (
        local_cluster(worker_nodes=0) as c,
        pytest.warns(Vla0Warning, match=r"the cluster has no CPU for the tasks"),
        ray_engine("ray", 1, c.address),
    ):
        pass
    assert not c.pids(), "a process of the cluster outlived its teardown"
