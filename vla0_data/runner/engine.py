"""Where per-episode work runs: in this process, a process pool, or Ray. Results come back in
task order whatever the engine, which is what makes the output independent of worker count."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import socket
import threading
import traceback
import weakref
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Literal, NamedTuple

from vla0_data.errors import Vla0Error

Engine = Literal["local", "ray"]
# Imported once in the fork server rather than in every worker's first task (the ROS type store
# alone takes a tenth of a second to import); a module that is not installed is skipped.
# "__main__" is multiprocessing's own default: the calling script, imported there once.
# Besides these, each pipeline's own task modules (TASK_MODULES).
PRELOAD = [
    "__main__",
    "vla0_data.cli.entry",  # our warnings as one line in the workers too, however this was started
    "vla0_data.runner.scan",
    "vla0_data.sources.messages",  # the readers of the built-in message formats (sources loads none)
    "vla0_data.sources.rosbags_backend",
    "vla0_data.sources.mcap_backend",
    "rosbags.highlevel",
    "rosbags.rosbag1",
    "rosbags.rosbag2",
    "rosbags.rosbag2.storage_mcap",
    "ruamel.yaml",
    "mcap.reader",
    "PIL.JpegImagePlugin",
    "PIL.PngImagePlugin",
    "numpy.ma",  # np.unique imports it on first use (numpy 2): 40 ms in each worker's first shard
]
# What each pipeline's workers import besides PRELOAD. A command's fork server (started by
# cli.entry) preloads its own pipeline's alone: every module the fork server imports delays its
# first worker, and export's would wait for convert's shard writing (and the reverse). A pool
# started from the Python API preloads convert's, the pipeline most callers pool.
TASK_MODULES: dict[str, tuple[str, ...]] = {
    "convert": ("vla0_data.convert.tasks", "vla0_data.convert.assemble"),
    "export": ("vla0_data.export.episode", "av", "pyarrow.parquet"),  # parts and mp4s, in the worker
}


# The pools of this process, by (pid, workers): a later conversion in the same process (a
# notebook, ``stats`` then ``convert``) reuses warm workers instead of starting new ones.
_POOLS: dict[tuple[Any, ...], ProcessPoolExecutor] = {}


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask: a container's or taskset's share,
    not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def resolve_workers(workers: int | None) -> int:
    """``None`` means every usable CPU; a number is taken as given (checked by the caller)."""
    return usable_cpus() if workers is None else workers


def make_pool(engine: Engine, workers: int) -> ProcessPoolExecutor | None:
    """The process pool for the local engine with ``workers`` > 1; None otherwise.

    A pool is kept for the life of the process and handed to every later caller asking for as
    many workers: its workers keep their imports and caches warm across phases and conversions.
    :func:`discard_pool` drops one after a failure, :func:`shutdown_pools` ends them all (they
    also end when the process exits).

    Workers are forked from a fork server started from a clean process with the task modules
    preloaded: they start in milliseconds, and none inherits this process's threads and locks
    (pyarrow, rosbags). As with any multiprocessing, a script calling this must guard its entry
    point with ``if __name__ == "__main__":``.
    """
    if engine != "local" or workers <= 1:
        return None
    key = (os.getpid(), workers, _storage_environment())
    if key not in _POOLS:
        _POOLS[key] = new_pool(workers)
    return _POOLS[key]


def _storage_environment() -> tuple[tuple[str, str | None], ...]:
    """The variables that decide which object store and identity a worker talks to (endpoint,
    region, credentials), as this process has them now."""
    from vla0_data.storage.registry import ENVIRONMENT

    return tuple((v, os.environ.get(v)) for v in ENVIRONMENT)


def start_fork_server(pipeline: str = "convert") -> None:
    """Start the fork server now, without waiting for it: it spends most of a second importing
    PRELOAD and ``pipeline``'s TASK_MODULES, on another core while this process goes on
    (importing its command line, reading the spec). Every pool of this process forks its
    workers from it."""
    from multiprocessing import forkserver

    multiprocessing.get_context("forkserver").set_forkserver_preload(_preload(pipeline))
    forkserver.ensure_running()


def _preload(pipeline: str) -> list[str]:
    return [*PRELOAD, *TASK_MODULES[pipeline]]


def new_pool(workers: int) -> ProcessPoolExecutor:
    """A pool like :func:`make_pool`'s that the caller owns (and shuts down)."""
    # What starting a worker imports, imported here rather than on the starting thread below.
    import multiprocessing.popen_forkserver

    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(_preload("convert"))  # where no fork server runs yet
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=_worker_init,
        initargs=(os.getpid(), _storage_environment()),
    )

    def start() -> None:
        # RuntimeError: the process is exiting (or the pool shut down), so none is needed
        with contextlib.suppress(RuntimeError):
            _STARTS[pool] = [pool.submit(_started) for _ in range(workers)]

    # Start every worker now, from a thread: the first start waits for the fork server's preload
    # (about a second), which this process spends preparing the first tasks instead. A submit
    # from the caller meanwhile waits for the thread (both take the pool's own lock). Not a daemon:
    # a worker half-started when this process exits would die with a traceback (its semaphores
    # gone), so an early exit waits for the starts, then shuts the pool down as usual.
    starter = threading.Thread(target=start, name="vla0-pool-start")
    starter.start()
    _STARTERS[pool] = starter
    return pool


# Each pool's worker-starting thread, joined before the pool is shut down, and what it submitted.
_STARTERS: weakref.WeakKeyDictionary[ProcessPoolExecutor, threading.Thread] = weakref.WeakKeyDictionary()
_STARTS: weakref.WeakKeyDictionary[ProcessPoolExecutor, list[Future[None]]] = weakref.WeakKeyDictionary()


def _worker_up(pool: ProcessPoolExecutor) -> bool:
    """Whether a worker of ``pool`` has started, and so would take a task at once."""
    return any(f.done() for f in _STARTS.get(pool, ()))


def _forked(pool: ProcessPoolExecutor) -> bool:
    """Whether every worker process of ``pool`` has been forked (they are up moments later): by
    the starting thread, or by this thread's own submits in between (a pool forks a worker per
    submit while it has fewer than its maximum), whichever came first."""
    starter = _STARTERS.get(pool)
    processes = getattr(pool, "_processes", None)  # the executor's own count, as it forks them
    if processes is not None and len(processes) >= getattr(pool, "_max_workers", 0) > 0:
        return True
    return starter is None or not starter.is_alive()


def _started_fully(pool: ProcessPoolExecutor) -> None:
    starter = _STARTERS.pop(pool, None)
    if starter is not None:
        starter.join()


def discard_pool(pool: ProcessPoolExecutor | None) -> None:
    """End a pool whose work failed or was interrupted (its queue may still hold that work, or a
    worker may have died), so that the next caller gets a fresh one."""
    if pool is None:
        return
    for key in [k for k, p in _POOLS.items() if p is pool]:
        del _POOLS[key]
    _started_fully(pool)
    manager = getattr(pool, "_executor_manager_thread", None)  # gone after shutdown: kept here
    pool.shutdown(wait=False, cancel_futures=True)
    if manager is not None:
        # Python 3.11's exit wakes every pool's manager thread without the pool's lock (it checks
        # that the wakeup pipe is open, then writes): a manager that closes the pipe in between
        # makes the exit print a traceback under a refused command's error. An idle pool's manager
        # is done in milliseconds; one still waiting for a running task is left to it after
        # DISCARD_WAIT_S (the workers end with this process).
        manager.join(DISCARD_WAIT_S)


# How long discard_pool waits for a pool's manager thread to finish shutting it down.
DISCARD_WAIT_S = 1.0


def shutdown_pools() -> None:
    """End every pool of this process and wait for its workers to exit."""
    while _POOLS:
        _, pool = _POOLS.popitem()
        _started_fully(pool)
        pool.shutdown(cancel_futures=True)


def _started() -> None:
    """A task that does nothing: submitting it makes the pool start a worker."""


def _worker_init(owner: int, storage: tuple[tuple[str, str | None], ...] = ()) -> None:
    """Workers are the parallelism: keep pyarrow's own thread pools from oversubscribing cores.

    A worker is forked from the fork server, whose environment is the one this process had when
    the server started: ``storage`` (the object-store variables as the pool's maker has them)
    is applied, so a worker reads ``s3://`` from the endpoint, with the credentials, its caller
    uses (a pool is kept per such environment, see :func:`make_pool`).

    A worker ends itself as soon as ``owner`` (the process that made the pool) has died, however
    it died: after a ``kill -9`` nothing else would end it, since a pool worker only waits on its
    task queue, whose write end the workers themselves hold (and the fork server lives as long as
    any worker does), so orphans would hold the dead owner's stdout open forever.

    Everything the fork server preloaded is frozen out of the garbage collector: a full
    collection writes to every object it tracks, which in a forked worker copies every inherited
    page (tens of MB, as page faults that tripled a scan's time)."""
    import gc

    for var, value in storage:
        if value is None:
            os.environ.pop(var, None)
        else:
            os.environ[var] = value

    import pyarrow as pa

    gc.freeze()
    exit_with(owner)
    _collect_warnings()

    pa.set_cpu_count(1)
    pa.set_io_thread_count(1)


def exit_with(owner: int) -> None:
    """End this process (``os._exit``) when process ``owner`` ends: a daemon thread blocks on a
    pidfd (Linux), or checks twice a second that ``owner`` still exists elsewhere."""
    try:
        fd = os.pidfd_open(owner)
    except ProcessLookupError:
        os._exit(70)
    except (AttributeError, OSError):  # no pidfds: not Linux, or a kernel older than 5.3
        fd = None

    import select  # here, not on the thread: see _submit
    import time

    def watch() -> None:
        if fd is not None:
            poller = select.poll()
            poller.register(fd, select.POLLIN)
            while not poller.poll():
                pass
        else:
            while True:
                try:
                    os.kill(owner, 0)
                except (ProcessLookupError, PermissionError):  # gone (or the pid reused by another user)
                    break
                time.sleep(0.5)
        os._exit(70)

    threading.Thread(target=watch, name="vla0-exit-with-owner", daemon=True).start()


def run_tasks(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    engine: Engine = "local",
    workers: int = 1,
    on_done: Callable[[int], None] | None = None,
    pool: ProcessPoolExecutor | None = None,
) -> list[Any]:
    """``[fn(t) for t in tasks]``, in parallel; ``on_done(i)`` after each finished task."""
    if not tasks:
        return []
    if engine == "local" and len(tasks) == 1:  # nothing beside it: no pool, no pickled result
        workers = 1
    return run_chained(fn, tasks, lambda i, r: (), None, engine, workers, on_first=on_done, pool=pool)


def run_chained(
    first: Callable[[Any], Any],
    tasks: Sequence[Any],
    follow: Callable[[int, Any], Sequence[Any]],
    then: Callable[[Any], Any] | None,
    engine: Engine = "local",
    workers: int = 1,
    on_first: Callable[[int], None] | None = None,
    on_then: Callable[[], None] | None = None,
    pool: ProcessPoolExecutor | None = None,
    meanwhile: Callable[[], None] | None = None,
    first_here: bool = True,
    idle: Callable[[], None] | None = None,
) -> list[Any]:
    """``first`` on every task, and ``then`` on every task of ``follow(i, first(tasks[i]))`` as
    soon as that result is in, so the second stage of early tasks overlaps the first stage of
    later ones (no worker waits for the slowest first-stage task). Returns the first-stage
    results in task order; ``then``'s results are not kept (it writes its own output). Without
    ``then``, ``follow`` must return no tasks. ``meanwhile`` runs here once, before the first
    ``follow``: what this process needs later (imports, its output folder made ready), done
    while the pool's workers start, or once they have the first tasks. ``idle`` runs here once:
    what this process needs after the run, done where it would wait anyway, for the pool's
    workers to be forked, or else once the last first-stage result has been followed, while the
    workers finish the run.
    ``first_here``: whether this process may run the first task itself while no worker is up
    (below); not where the first task is one of many small ones (a recording's scan windows),
    which the workers take as they come up.

    In one process the first stage runs to the end before any ``then``: a bad input among the
    first tasks is reported before any long second-stage work starts."""
    if engine == "ray":
        return _chained_ray(first, tasks, follow, then, workers, on_first, on_then, meanwhile, idle)
    then = then or _no_then
    if engine != "local":
        raise Vla0Error(f"unknown engine {engine!r}; use 'local' or 'ray'")
    if workers <= 1:
        if meanwhile:
            meanwhile()
        firsts = []
        for i, t in enumerate(tasks):
            firsts.append(first(t))
            if on_first:
                on_first(i)
        for i, r in enumerate(firsts):
            todo = follow(i, r)
            if idle and i == len(firsts) - 1:
                idle()
            for t in todo:
                then(t)
                if on_then:
                    on_then()
        return firsts
    pool = pool or make_pool(engine, workers)
    assert pool is not None
    results: list[Any] = [None] * len(tasks)
    followed = 0
    try:
        # While the pool's workers are still starting (the fork server's preload takes most of a
        # second), this process first does ``meanwhile`` (work it needs later), then queues the
        # tasks but the first. Submitting waits for the workers' processes to be forked (the
        # preload's end): once they are, they are up in moments, with every module they need
        # imported, so the first task goes to the pool too rather than be run here with its
        # readers imported cold. Only where nothing was queued and no worker is on its way does
        # this process run the first task itself. Its second stage follows at once: two tasks a
        # worker go to the pool, so that each has work the moment it is up, and this process
        # works through the rest until a worker is up. A submit that would wait for the fork is
        # preceded by ``idle``: the fork server's preload is the start-up's longest part, and a
        # core is free while it lasts, where after the last follow the workers have every core.
        def idle_before_the_fork() -> None:
            nonlocal idle
            if idle and not _forked(pool):
                idle()
                idle = None

        here = first_here and not _worker_up(pool)
        if here and meanwhile:
            meanwhile()
            meanwhile = None
        if len(tasks) > 1 or not here:
            idle_before_the_fork()
        pending = {_submit(pool, first, t): i for i, t in enumerate(tasks) if i > 0 or not here}
        if here and (_worker_up(pool) or _forked(pool)):
            here = False
            pending[_submit(pool, first, tasks[0])] = 0
        if here:
            results[0] = first(tasks[0])
            if on_first:
                on_first(0)
            held = deque(follow(0, results[0]))
            followed = 1
            if held:
                idle_before_the_fork()
            for _ in range(min(2 * workers, len(held))):
                pending[_submit(pool, then, held.popleft())] = -1
            if idle and followed == len(tasks):
                idle()
            while held and not _worker_up(pool):
                then(held.popleft())
                if on_then:
                    on_then()
            for t in held:
                pending[_submit(pool, then, t)] = -1
        if meanwhile:
            meanwhile()
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                i = pending.pop(fut)
                if i < 0:  # a second-stage task
                    _outcome(fut)
                    if on_then:
                        on_then()
                    continue
                results[i] = _outcome(fut)
                if on_first:
                    on_first(i)
                for t in follow(i, results[i]):
                    pending[_submit(pool, then, t)] = -1
                followed += 1
                if idle and followed == len(tasks):
                    idle()
    except BaseException:
        discard_pool(pool)
        raise
    return results


def _submit(pool: ProcessPoolExecutor, fn: Callable[[Any], Any], task: Any) -> Future[bytes]:
    """``fn(task)`` on ``pool``; :func:`_outcome` gives its result or raises its error.

    Both travel pickled inside bytes and are unpickled by :func:`_outcome` on the thread that
    waits for them. Left to the pool, its manager thread would unpickle them, importing the
    modules of their classes beside this thread's own imports; two threads importing modules of
    one package at once can find it half-initialised (``KeyError`` from importlib)."""
    return pool.submit(_pickled_call, fn, task)


class _Raised(NamedTuple):
    error: Exception
    trace: str  # as the worker formatted it


class _RemoteTraceback(Exception):
    """The worker's traceback, as the ``__cause__`` of the error it raised."""

    def __str__(self) -> str:
        return str(self.args[0])


# Our warnings a worker has given since its last result, sent with the next one.
_TOLD: list[str] = []


def _collect_warnings() -> None:
    """In a worker, keep our warnings for the caller instead of printing them: each worker would
    print what the others (and the caller) print for the same recording, so a two-worker run
    said every warning three times. The caller gives each text once (:func:`_outcome`)."""
    import warnings

    from vla0_data.errors import Vla0Warning

    shown = warnings.showwarning

    def keep(message, category, filename, lineno, file=None, line=None) -> None:
        if issubclass(category, Vla0Warning):
            _TOLD.append(str(message))
        else:
            shown(message, category, filename, lineno, file, line)

    keep._vla0 = True  # type: ignore[attr-defined]  # not wrapped again by show_warnings_as_ours
    warnings.showwarning = keep


def _pickled_call(fn: Callable[[Any], Any], task: Any) -> bytes:
    value = _called(fn, task)
    told = _TOLD.copy()
    _TOLD.clear()
    return _pickled(value, told)


def _called(fn: Callable[[Any], Any], task: Any) -> Any:
    try:
        return fn(task)
    except Exception as e:
        return _Raised(e, "".join(traceback.format_exception(e)))


def _pickled(value: Any, told: list[str]) -> bytes:
    try:
        return pickle.dumps((value, told), pickle.HIGHEST_PROTOCOL)
    except Exception:  # an error that cannot be pickled: the engine reports it as it can
        if isinstance(value, _Raised):
            raise value.error from None
        raise


def _ray_call(fn: Callable[[Any], Any], task: Any) -> bytes:
    """A Ray task, as a pool worker runs one (:func:`_pickled_call`): its value or error, and our
    warnings it gave, pickled for the driver, which shows each text once and raises the error as
    it was raised (one line, not Ray's traceback). Each call keeps its own warnings: a cluster's
    worker outlives runs, and Python shows a text once a process."""
    import warnings

    from vla0_data.errors import Vla0Warning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", Vla0Warning)
        value = _called(fn, task)
    for w in caught:  # other warnings as Python shows them, in the worker's log
        if not issubclass(w.category, Vla0Warning):
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return _pickled(value, [str(w.message) for w in caught if issubclass(w.category, Vla0Warning)])


def _outcome(fut: Future[bytes]) -> Any:
    return _unpacked(fut.result())


def _unpacked(data: bytes) -> Any:
    got, told = pickle.loads(data)
    if told:
        import warnings

        from vla0_data.errors import Vla0Warning

        for text in told:  # once each: the default filter shows a text once from here
            warnings.warn(text, Vla0Warning, stacklevel=1)
    if isinstance(got, _Raised):
        got.error.__cause__ = _RemoteTraceback(got.trace)
        raise got.error
    return got


def _no_then(task: Any) -> None:
    raise AssertionError(f"run_chained: follow gave {task!r} but no second-stage function")


def _chained_ray(first, tasks, follow, then, workers, on_first, on_then, meanwhile=None, idle=None):
    ray = _ray(workers)
    call = ray.remote(_ray_call).options(**task_options())
    index = {call.remote(first, t): i for i, t in enumerate(tasks)}
    results: list[Any] = [None] * len(tasks)
    pending = list(index)
    followed = 0
    try:
        if meanwhile:
            meanwhile()
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                value = _unpacked(ray.get(ref))
                i = index.pop(ref, -1)
                if i < 0:
                    if on_then:
                        on_then()
                    continue
                results[i] = value
                if on_first:
                    on_first(i)
                pending += [call.remote(then, t) for t in follow(i, value)]
                followed += 1
                if idle and followed == len(tasks):
                    idle()
    except Exception:
        # A task's error: the rest of the run's work is not wanted. Not on an interruption (SIGINT,
        # SIGTERM): the process is ending, and Ray ends its tasks as it shuts down, where a cancel
        # races their completion in Ray's core worker, which aborts (a check of its task table).
        for ref in pending:
            ray.cancel(ref)
        raise
    return results


# Every task is retried when its worker or node dies (Ray's system failures), never after an
# exception of its own (a bad input fails the run, at once). A retry is safe because every task
# writes whole files under temporary names and renames them (or PUTs each whole, into object
# storage), and writes the same bytes each time.
TASK_OPTIONS: dict[str, Any] = {"max_retries": 3, "retry_exceptions": False, "num_cpus": 1}


def task_options() -> dict[str, Any]:
    """:data:`TASK_OPTIONS`, and the object-store variables this process has set (endpoint,
    region, credentials) as the tasks' ``runtime_env``: a worker on another node starts with the
    environment of that node's Ray, which need not name the store this run reads and writes.
    Ray merges them into a job's own ``env_vars``."""
    env = {var: value for var, value in _storage_environment() if value is not None}
    return {**TASK_OPTIONS, "runtime_env": {"env_vars": env}} if env else dict(TASK_OPTIONS)


def location(path: str | os.PathLike[str], engine: Engine) -> str:
    """``path`` as a task of ``engine`` opens it: for Ray, where a task on any node can (a URI,
    ``scheme://...``, as it is; a local path made absolute, since a Ray worker's working folder
    is not the driver's); for the local pool, as given."""
    text = os.fspath(path)
    return text if engine != "ray" or "://" in text else os.path.abspath(text)


def ray_address(address: str | None) -> str | None:
    """The cluster to join: ``address``, else ``RAY_ADDRESS``; None: start a Ray of our own."""
    return address or os.environ.get("RAY_ADDRESS") or None


@contextlib.contextmanager
def ray_engine(engine: Engine, workers: int, address: str | None = None) -> Iterator[None]:
    """Ray ready for one run of ``engine`` "ray" (nothing for "local").

    With an address (``host:port``, ``auto``, ``ray://host:port``, or ``RAY_ADDRESS``), this
    process joins that cluster as a driver for the run and leaves it after: ``ray.shutdown`` on
    a joined cluster ends this driver's job (and with it anything the run left there) and stops
    no process of the cluster. Without one, it starts a Ray of its own with ``workers`` CPUs,
    kept for later runs of this process and ended, with every process of it, when this process
    ends however it ends (:mod:`vla0_data.runner._reaper`). Given an address while that Ray of
    its own is up (an earlier run of this process), it ends that Ray and joins the address. A Ray
    this process had already initialised (a notebook's ``ray.init``) is used as it is and left as
    it is; an address given beside it is refused unless it names that same cluster."""
    if engine != "ray":
        if address is not None:
            raise Vla0Error(f"--ray-address {address} needs --engine ray (the engine is {engine!r})")
        yield
        return
    ray = _import_ray()
    target = ray_address(address)
    if ray.is_initialized() and target is not None and _gcs_address(ray) in _OWN_RAY:
        ray.shutdown()  # the local Ray an earlier run started here: the address is asked for now
    if ray.is_initialized() or target is None:
        if target is not None:
            _check_joined(ray, target)
        _ray(workers)
        yield
        return
    _join(ray, target)
    try:
        yield
    finally:
        ray.shutdown()


def _import_ray():
    try:
        import ray
    except ImportError:
        raise Vla0Error("engine 'ray' needs Ray: pip install 'vla0-data[ray]'") from None
    return ray


def _join(ray: Any, address: str) -> None:
    """Connect to the running cluster at ``address`` as a driver; refused in one line. Where
    nothing answers at a ``host:port``, at once: Ray itself retries for minutes."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if host and port.isdigit():
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=10).close()
        except OSError as e:
            why = e.strerror or type(e).__name__
            raise Vla0Error(f"ray address {address}: cannot join the cluster ({why})") from None
    try:
        _init(ray, address=address, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError, TimeoutError) as e:
        why = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise Vla0Error(f"ray address {address}: cannot join the cluster ({why})") from None
    if ray.cluster_resources().get("CPU", 0) < 1:  # every task asks for one: none would start
        import warnings

        from vla0_data.errors import Vla0Warning

        warnings.warn(
            f"ray address {address}: the cluster has no CPU for the tasks (no worker node has "
            "joined, or every one was lost): the run waits until a node with a CPU joins",
            Vla0Warning,
            stacklevel=2,
        )


def _init(ray: Any, **options: Any) -> None:
    """``ray.init``, this process's SIGTERM and SIGINT handling kept: Ray installs a failure
    handler for SIGTERM in C, which dumps a stack and ends the process with 15, where the command
    says "terminated (SIGTERM)" in one line and exits 143, its pools shut down. Ray's own INFO
    lines ("Started a local Ray instance", "Connecting to existing Ray cluster") are left out:
    the command says which engine ran, and Ray's warnings still show."""
    import logging
    import signal
    import threading

    main = threading.current_thread() is threading.main_thread()
    kept = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)} if main else {}
    ray.init(logging_level=logging.WARNING, **options)
    for s, handler in kept.items():
        if handler is not None:
            signal.signal(s, handler)


def _ray(workers: int):
    """The ``ray`` module, initialised: on RAY_ADDRESS's cluster when set, else a local Ray of
    ``workers`` CPUs started here and watched by the reaper (a joined cluster is never watched:
    the reaper kills every process of the Ray session it is given)."""
    ray = _import_ray()
    if not ray.is_initialized():
        address = ray_address(None)
        if address:
            _join(ray, address)
        else:
            from vla0_data.runner.checks import check_workers_here

            check_workers_here(workers, "a Ray started here", "--ray-address runs on a cluster's CPUs")
            _init(
                ray,
                address="local",  # a Ray of its own even where one was started here (ray start)
                num_cpus=max(workers, 1),
                ignore_reinit_error=True,
                log_to_driver=False,
                include_dashboard=False,
            )
            own = _gcs_address(ray)
            if own is not None:
                _OWN_RAY.add(own)
            _watch_local_ray()
    return ray


# The GCS addresses of the local Rays this process started itself (not a joined cluster, not
# the caller's own ``ray.init``): only such a one may be ended for another address.
_OWN_RAY: set[str] = set()


def _gcs_address(ray: Any) -> str | None:
    try:
        return str(ray.get_runtime_context().gcs_address)
    except Exception:  # a Ray too old or too new to say
        return None


def _check_joined(ray: Any, address: str) -> None:
    """Refuse ``address`` where the caller's own Ray is connected to another cluster."""
    current = _gcs_address(ray)
    if current is None or address == "auto" or "://" in address:  # nothing to compare
        return
    if address != current:
        raise Vla0Error(
            f"ray address {address}: this process is already connected to the Ray cluster at "
            f"{current}; call ray.shutdown() first, or leave the address out to use that one"
        )


def _watch_local_ray() -> None:
    """Start :mod:`vla0_data.runner._reaper` for the local cluster this process just started,
    so that nothing of it outlives this process (see there). Skipped where Ray does not say
    where its session lies, or without pidfds."""
    import subprocess
    import sys

    try:
        from ray._private import worker

        session = worker._global_node.get_session_dir_path()
    except Exception:  # a private API: without it, Ray's own clean-up is all there is
        return
    if not hasattr(os, "pidfd_open") or not os.path.isdir("/proc"):
        return
    subprocess.Popen(
        [sys.executable, "-m", "vla0_data.runner._reaper", str(os.getpid()), session],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
