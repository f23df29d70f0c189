"""A real multi-node Ray cluster on this machine, for tests and benchmarks: a head and worker
nodes (``ray.cluster_utils.Cluster``), every address on loopback, and nothing of it left
behind however the caller ends.

The cluster's processes are started by this process. They are ended by ``Cluster.shutdown``,
then whatever still holds a file of the cluster's session folder is killed; and a watcher
(:mod:`vla0_data.runner._reaper`) started beside it kills them if this process dies first
(a test killed on timeout). Drivers run in other processes (the command under test) and join it
with ``address`` and the environment of :attr:`LocalCluster.env`.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

# Ray's own choice of a node's address is the one its route to the outside would use; where
# Ray clusters are "not enabled" (its switch for Windows and macOS) it is the loopback address.
# So with this set, a cluster, its drivers and every connection between them stay on 127.0.0.1.
LOOPBACK = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
MB = 1 << 20


@dataclass
class LocalCluster:
    cluster: Any  # ray.cluster_utils.Cluster
    session: str  # the Ray session folder of every node
    workers: list[Any]  # the worker nodes (``ray._private.node.Node``), in the order they were added

    @property
    def address(self) -> str:
        """What a driver joins: ``127.0.0.1:PORT`` of the head's GCS."""
        return self.cluster.address

    @property
    def client_address(self) -> str:
        """What a Ray Client driver joins: ``ray://127.0.0.1:PORT`` of the head's client server."""
        return f"ray://127.0.0.1:{self.cluster.head_node._ray_params.ray_client_server_port}"

    @property
    def env(self) -> dict[str, str]:
        """The environment for a driver process that joins the cluster."""
        return {**os.environ, **LOOPBACK}

    def pids(self) -> list[int]:
        """Every live process of the cluster: those with a file of its session folder open."""
        from vla0_data.runner._reaper import holders

        return sorted(p for p in holders(self.session) if p != os.getpid())

    def state(self) -> Any:
        """The cluster's GCS tables (``ray._private.state.GlobalState``: actors, placement
        groups, jobs, task events), read without joining the cluster as a driver."""
        return self.cluster.global_state


@contextlib.contextmanager
def local_cluster(
    worker_nodes: int = 2, cpus_per_node: int = 1, object_store_mb: int = 80
) -> Iterator[LocalCluster]:
    """A head with no CPU of its own (so tasks run on the worker nodes only) and a Ray Client
    server, and ``worker_nodes`` nodes of ``cpus_per_node`` CPUs each, torn down when the block
    ends."""
    before = {k: os.environ.get(k) for k in LOOPBACK}
    os.environ.update(LOOPBACK)
    from ray._private import ray_constants
    from ray.cluster_utils import Cluster

    enabled = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False  # the switch above, where Ray was imported before
    node = {"node_ip_address": "127.0.0.1", "object_store_memory": object_store_mb * MB}
    cluster = Cluster(
        initialize_head=True,
        head_node_args={
            **node,
            "num_cpus": 0,
            "include_dashboard": False,
            "ray_client_server_port": _free_port(),
        },
        enable_token_auth=False,
    )
    session = cluster.head_node.get_session_dir_path()
    reaper = subprocess.Popen(
        [sys.executable, "-m", "vla0_data.runner._reaper", str(os.getpid()), session],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        workers = [cluster.add_node(**node, num_cpus=cpus_per_node) for _ in range(worker_nodes)]
        cluster.wait_for_nodes()
        yield LocalCluster(cluster, session, workers)
    finally:
        try:
            cluster.shutdown()
        finally:
            left = LocalCluster(cluster, session, []).pids()
            for pid in left:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            reaper.kill()
            reaper.wait()
            ray_constants.ENABLE_RAY_CLUSTER = enabled
            for k, v in before.items():
                os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
