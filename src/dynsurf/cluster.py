"""Where long, splittable work runs: in this process, or on a Dask cluster (docs/cluster.md).

Every stage that scales out (the tiled graph build, the default codec's fit sums and its
encoding) is written as independent tasks -- a module-level function applied to picklable
items -- and handed to a `TaskRunner`:

    with open_runner(workers=None, scheduler=None) as runner:   # in-process, no extra deps
        for i, result in runner.map_unordered(work, items, label="tiles"):
            ...

`workers=N` starts a local Dask cluster of N single-threaded worker processes;
`scheduler="tcp://host:8786"` uses a running one. Either needs the optional extra
`pip install 'dynsurf[cluster]'`. A task whose worker dies is run again elsewhere; a task
that raises is an error of the whole map (the first one is re-raised in the caller, the
others are cancelled).

Rules for tasks (what makes a map give the same result on every runner):

- A task is a pure function of its item: the same item gives the same result wherever and
  however often it runs (a task whose worker dies is run again from the start, so anything
  it writes -- a tile file in a work directory -- is written atomically under a name that
  depends on the item only). Seeds travel inside the item; never read global random state.
- Results carry their index: `map_unordered` yields them in the order they finish, so a
  caller that sums or concatenates puts them in index order first when the order matters
  (floating-point sums in another order differ in the last bits).
- Items and results travel between processes: keep them small (paths and index ranges in,
  partial sums and edge lists out). A large read-only input goes through `share` once; put
  its handle directly in the item (an element of a tuple, list or dict: Dask replaces it by
  the value there, not inside other objects).
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import re
import shutil
import stat
import tempfile
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Protocol, TypeVar, cast

from dynsurf.errors import DynsurfError, InvalidValueError

if TYPE_CHECKING:  # the extra is optional: imported lazily, only by a Dask runner
    from distributed import Client, Future, LocalCluster

T = TypeVar("T")
R = TypeVar("R")

#: (done, total) tasks
TaskProgress = Callable[[int, int], None]
#: (label, done, total): every map of a runner (`open_runner(on_tasks=...)`), e.g. the CLI's
#: tasks-done bars
TasksListener = Callable[[str, int, int], None]

#: the memory each local worker may use before its nanny restarts it (issue 12's goal)
DEFAULT_MEMORY_LIMIT = "2GB"
#: how many workers may die running one task before the map fails (Dask's default is 3; a
#: local cluster of a busy machine gets more room)
ALLOWED_FAILURES = 10
#: seconds to reach a scheduler (and to see its first worker) before giving up
CONNECT_TIMEOUT_S = 10.0

EXTRA_HINT = "pip install 'dynsurf[cluster]'"


class ClusterError(DynsurfError):
    """The cluster cannot be started or reached, the optional extra is missing, or a task
    was lost with every worker that tried it."""


def _distributed() -> ModuleType:
    """`distributed`, or one clear error saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise ClusterError(f"--workers and --scheduler run on Dask, which is not installed: "
                           f"{EXTRA_HINT}") from None
    return distributed


def require_extra() -> None:
    """Fail early (before any work) when the Dask extra is not installed."""
    _distributed()


class TaskRunner(Protocol):
    """Runs independent tasks; `workers` of them at once."""

    @property
    def workers(self) -> int: ...

    def share(self, value: T) -> T:
        """A handle on a large read-only value that tasks receive inside their items (on a
        cluster it is sent to the workers once, not with every task)."""
        ...

    def map_unordered(
        self, fn: Callable[[T], R], items: Sequence[T], *, label: str,
        progress: TaskProgress | None = None,
    ) -> Iterator[tuple[int, R]]:
        """`fn(items[i])` for every i, yielded as `(i, result)` in the order they finish.
        `fn` must be a module-level function (it is pickled by reference). `progress`
        hears `(0, n)` first, then `(done, n)` as tasks finish."""
        ...


class SerialRunner:
    """The default: every task in this process, one after another, in order."""

    workers = 1

    def __init__(self, on_tasks: TasksListener | None = None) -> None:
        self.on_tasks = on_tasks

    def share(self, value: T) -> T:
        return value

    def map_unordered(
        self, fn: Callable[[T], R], items: Sequence[T], *, label: str,
        progress: TaskProgress | None = None,
    ) -> Iterator[tuple[int, R]]:
        n = len(items)
        report = _reporter(label, progress, self.on_tasks)
        report(0, n)
        for i, item in enumerate(items):
            result = fn(item)
            report(i + 1, n)
            yield i, result


def _reporter(label: str, progress: TaskProgress | None,
              on_tasks: TasksListener | None) -> TaskProgress:
    """One `(done, total)` callback telling the map's caller and the runner's listener."""

    def report(done: int, total: int) -> None:
        if progress is not None:
            progress(done, total)
        if on_tasks is not None:
            on_tasks(label, done, total)

    return report


def _dynsurf_version() -> str:
    """Run on each worker: the dynsurf it imports (a worker without dynsurf fails here)."""
    from dynsurf.version import __version__

    return __version__


class DaskRunner:
    """Tasks on a Dask cluster: a `LocalCluster` it started (`close` stops it), or a running
    scheduler it connected to (`close` only disconnects)."""

    def __init__(self, client: Client, cluster: LocalCluster | None, *, description: str,
                 memory_limit: str | int | None = None, dashboard: bool = True,
                 on_tasks: TasksListener | None = None, scratch: Path | None = None) -> None:
        self._client = client
        self._cluster = cluster
        self._scratch = scratch  # the local workers' scratch folder, removed by close
        self._shared: list[Future] = []
        self.description = description
        self.memory_limit = memory_limit
        self.dashboard = dashboard
        self.on_tasks = on_tasks

    @property
    def address(self) -> str:
        return str(self._client.scheduler.address)

    @property
    def dashboard_link(self) -> str | None:
        """The scheduler's dashboard, where it has one."""
        link = self._client.dashboard_link
        return str(link) if link and self.dashboard else None

    @property
    def workers(self) -> int:
        """Tasks that can run at once now: the worker threads of the cluster (a local
        worker has one; a remote one has what `dask worker --nthreads` gave it)."""
        return max(1, sum(int(n) for n in self._client.nthreads().values()))

    def share(self, value: T) -> T:
        # scatter([value]) keeps a list or dict value whole (scatter(value) would split it);
        # broadcast: every worker gets a copy now, not at each task's first use
        (future,) = self._client.scatter([value], broadcast=True, hash=False)
        self._shared.append(future)  # kept alive as long as the runner
        return cast(T, future)  # tasks receive the value itself where the handle sits

    def map_unordered(
        self, fn: Callable[[T], R], items: Sequence[T], *, label: str,
        progress: TaskProgress | None = None,
    ) -> Iterator[tuple[int, R]]:
        distributed = _distributed()
        from distributed.scheduler import KilledWorker

        n = len(items)
        report = _reporter(label, progress, self.on_tasks)
        report(0, n)
        if n == 0:
            return
        token = uuid.uuid4().hex[:8]
        keys = [f"{label}-{token}-{i}" for i in range(n)]
        # retries=0: a task that raises is not run again (it would raise again); a task whose
        # worker died is rerun by the scheduler (allowed-failures), not counted as a retry
        futures: list[Future] = self._client.map(fn, list(items), key=keys, pure=False,
                                                 retries=0)
        index = {k: i for i, k in enumerate(keys)}
        pending = dict(zip(keys, futures, strict=True))
        finished = distributed.as_completed(futures, loop=self._client.loop)
        del futures  # from here on a result lives on the cluster only until we hold it
        done = 0
        try:
            for future in finished:
                i = index[future.key]
                try:
                    result = future.result()
                except KilledWorker:
                    raise ClusterError(
                        f"{label}: task {i} of {n} was lost with every worker that ran it "
                        f"(each died; out of memory? "
                        f"{self._memory_hint()})") from None
                except distributed.client.FutureCancelledError:
                    raise ClusterError(f"{label}: task {i} of {n} was cancelled on the "
                                       f"cluster ({self.description})") from None
                pending.pop(future.key, None)
                del future
                done += 1
                report(done, n)
                yield i, result
        finally:
            if pending:  # an error, Ctrl-C or a caller that stopped early: cancel the rest
                with suppress(Exception):  # the cluster is already gone: nothing to cancel
                    self._client.cancel(list(pending.values()))
            pending.clear()

    def _memory_hint(self) -> str:
        if self.memory_limit is None:
            return "see the workers' --memory-limit"
        return f"each local worker may use {self.memory_limit}"

    def close(self) -> None:
        """Disconnect, and stop the local cluster and its worker processes if we started it."""
        self._shared.clear()
        try:
            self._client.close()
        finally:
            try:
                if self._cluster is not None:
                    _close_cluster(self._cluster)
            finally:
                if self._scratch is not None:
                    release_scratch(self._scratch)


def _close_cluster(cluster: LocalCluster) -> None:
    """Stop a local cluster. Stopped while a worker was still starting (a Ctrl-C soon after
    the start, or during a nanny's restart), Dask's close fails an assertion on that
    worker's state after stopping the rest; the cluster is then marked closed, so Dask's
    exit hook does not try again and print that traceback (its worker processes end with
    this one: they watch their parent)."""
    try:
        cluster.close()
    except AssertionError:
        from distributed.core import Status

        cluster.status = Status.closed


def dask_setup(worker: object) -> None:
    """Run in each local worker process as it starts (Dask's `preload`): the worker ignores
    SIGINT. A terminal's Ctrl-C reaches the whole process group; the workers then leave it to
    this process, which cancels the tasks and stops them, instead of each printing a
    KeyboardInterrupt traceback."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def _sigint_held() -> Iterator[None]:
    """SIGINT blocked in this thread while a local cluster starts. The threads the cluster
    starts here (its event loop, the nannies' process watchers) inherit the blocked signal,
    and so do the worker processes they spawn, now and on every restart: a terminal's
    Ctrl-C, which reaches the whole process group, is handled by this process alone (it
    cancels the tasks and stops the workers) instead of each worker printing a
    KeyboardInterrupt traceback -- also while a worker is still starting. A Ctrl-C during
    the start waits, and is raised as soon as the cluster is up."""
    import signal
    import threading

    if (not hasattr(signal, "pthread_sigmask")
            or threading.current_thread() is not threading.main_thread()):
        yield
        return
    # multiprocessing's resource tracker, when first started, unblocks SIGINT in the thread
    # that starts it (the cluster's event loop): start it here first
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


#: the local workers' scratch folders: `dynsurf-dask-` + mkdtemp's 8 characters, in the
#: temporary folder, each holding an owner file that its driver keeps locked
#: (`claim_scratch`)
_SCRATCH_PREFIX = "dynsurf-dask-"
_SCRATCH_NAME = re.compile(re.escape(_SCRATCH_PREFIX) + r"[a-z0-9_]{8}")
_SCRATCH_OWNER = ".dynsurf-owner.lock"
_SCRATCH_MARK = "dynsurf-dask-scratch"  # the owner file's "kind": what makes a folder ours
_MAX_OWNER_BYTES = 4096
_scratch_locks: dict[Path, int] = {}  # scratch folder -> the descriptor holding its lock


def claim_scratch(base: Path | None = None) -> Path:
    """A new scratch folder for local Dask workers, in `base` (default: the temporary
    folder), held by this process: an exclusive `flock` on its owner file, which the kernel
    drops when the process dies, even by `kill -9`. The owner file names dynsurf, this pid
    and its start time (for a person reading it; the lock is what proves a live owner).
    Stale folders of dead drivers are removed first (`remove_stale_scratch`)."""
    root = Path(tempfile.gettempdir() if base is None else base)
    remove_stale_scratch(root)
    for _ in range(8):
        scratch = Path(tempfile.mkdtemp(prefix=_SCRATCH_PREFIX, dir=root))
        fd = os.open(scratch / _SCRATCH_OWNER,
                     os.O_CREAT | os.O_EXCL | os.O_RDWR | os.O_CLOEXEC | os.O_NOFOLLOW, 0o600)
        try:
            # blocks only while another run's sweep holds it: that sweep saw the new folder
            # before it was locked, took it for a dead driver's and removed it; start over
            fcntl.flock(fd, fcntl.LOCK_EX)
            if not _same_file(fd, scratch / _SCRATCH_OWNER):
                os.close(fd)
                continue
            os.write(fd, json.dumps({"kind": _SCRATCH_MARK, "pid": os.getpid(),
                                     "started": _process_start()}).encode())
        except BaseException:
            os.close(fd)
            shutil.rmtree(scratch, ignore_errors=True)
            raise
        _scratch_locks[scratch] = fd
        return scratch
    raise ClusterError(f"cannot make a Dask scratch folder in {root}: another process keeps "
                       "removing them")


def release_scratch(scratch: Path) -> None:
    """Remove a scratch folder `claim_scratch` made, then drop its lock."""
    shutil.rmtree(scratch, ignore_errors=True)
    fd = _scratch_locks.pop(scratch, None)
    if fd is not None:
        os.close(fd)


def remove_stale_scratch(base: Path | None = None) -> list[Path]:
    """Remove the scratch folders in `base` (default: the temporary folder) that are
    provably ours and whose driver is dead; returns them. Provably ours: named as
    `claim_scratch` names them, a real folder (not a link) of this user, holding a regular
    owner file of this user with dynsurf's mark; dead: that file's lock is free (a live
    driver holds it). Anything else -- another user's folder, a folder without that owner
    file (Dask's own, or one from before this rule), a link, a live driver's -- is left
    alone."""
    root = Path(tempfile.gettempdir() if base is None else base)
    removed: list[Path] = []
    try:
        names = [e.name for e in os.scandir(root)]
    except OSError:
        return removed
    for name in names:
        if _SCRATCH_NAME.fullmatch(name) and _remove_if_stale(root, name):
            removed.append(root / name)
    return removed


def _remove_if_stale(root: Path, name: str) -> bool:
    """Remove scratch folder `root/name` if it is ours and its owner is dead (holding its
    lock meanwhile, so a driver that just made it and has not locked it yet sees it gone)."""
    try:
        dfd = os.open(root / name, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:  # gone, a link, not a folder, not ours to read
        return False
    try:
        if os.fstat(dfd).st_uid != os.getuid():
            return False
        try:
            fd = os.open(_SCRATCH_OWNER, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC,
                         dir_fd=dfd)
        except OSError:
            return False
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid():
                return False
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return False  # its driver is alive
            if not _marked_ours(fd):
                return False
            # the folder we opened is still the one under that name (not swapped meanwhile)
            if not _same_file(dfd, root / name):
                return False
            shutil.rmtree(root / name, ignore_errors=True)
            return True
        finally:
            os.close(fd)
    finally:
        os.close(dfd)


def _marked_ours(fd: int) -> bool:
    """The owner file open at `fd` is one `claim_scratch` wrote."""
    try:
        text = os.pread(fd, _MAX_OWNER_BYTES + 1, 0)
        mark = json.loads(text) if len(text) <= _MAX_OWNER_BYTES else None
    except (OSError, ValueError):
        return False
    return isinstance(mark, dict) and mark.get("kind") == _SCRATCH_MARK


def _same_file(fd: int, path: Path) -> bool:
    """`path` (not followed if a link) is the file open at `fd`."""
    try:
        a, b = os.fstat(fd), os.lstat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _process_start() -> float | None:
    """This process's start time (seconds since the epoch) where /proc tells it."""
    try:
        fields = Path(f"/proc/{os.getpid()}/stat").read_text().rsplit(")", 1)[1].split()
        boot = next(float(line.split()[1]) for line in Path("/proc/stat").read_text()
                    .splitlines() if line.startswith("btime "))
        return boot + int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError, StopIteration):
        return None


def _local_runner(workers: int, *, memory_limit: str | int, dashboard: bool,
                  allowed_failures: int) -> DaskRunner:
    distributed = _distributed()
    import dask

    # the workers' scratch space in a folder of our own, removed when the runner closes
    # (also on Ctrl-C or SIGTERM; Dask's default, dask-scratch-space in the temporary
    # folder, kept one worker folder per start)
    scratch = claim_scratch()
    cluster: LocalCluster | None = None
    client: Client | None = None
    try:
        # a Ctrl-C held back during the start is raised as this block ends (_sigint_held):
        # the cluster it started is then stopped below, not left to Dask's exit hook
        with (dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures,
                               "temporary-directory": str(scratch)}),  # the scheduler's too
              _sigint_held()):
            try:
                cluster = distributed.LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True,
                    memory_limit=memory_limit, host="127.0.0.1", local_directory=str(scratch),
                    dashboard_address=":8787" if dashboard else None,
                    # without a dashboard the scheduler still serves /health: any free port
                    scheduler_kwargs=None if dashboard else {"dashboard_address": ":0"},
                    preload=[__name__],  # dask_setup above
                    # every failure that matters reaches the caller as an exception; the
                    # scheduler's own log lines (a worker restarted, keys re-gathered) would
                    # only interleave with the progress bars
                    silence_logs=logging.CRITICAL,
                )
            except ValueError as e:  # e.g. a memory limit that is not a size
                raise InvalidValueError(f"cannot start {workers} local Dask workers: {e}"
                                        ) from None
            client = distributed.Client(cluster, set_as_default=False)
    except BaseException:
        try:
            if client is not None:
                with suppress(Exception):
                    client.close()
            if cluster is not None:
                _close_cluster(cluster)
        finally:
            release_scratch(scratch)
        raise
    assert cluster is not None and client is not None
    return DaskRunner(client, cluster, memory_limit=memory_limit, dashboard=dashboard,
                      description=f"{workers} local workers, {memory_limit} each",
                      scratch=scratch)


#: largest scheduler file read (`dask scheduler --scheduler-file` writes a few hundred bytes)
MAX_SCHEDULER_FILE_BYTES = 1 << 20
_FILE_HINT = ("expected the JSON object with an \"address\" that `dask scheduler "
              "--scheduler-file FILE` writes")


def scheduler_address(scheduler: str) -> str:
    """The address `--scheduler` names: `scheduler` itself (tcp://host:8786), or the
    "address" of the scheduler file it names (`*.json`, or any existing file). A file that is
    not one, or an address Dask cannot parse, is one ClusterError naming it -- before any
    connection is tried (Dask itself fails on them with an AssertionError after its
    timeouts)."""
    file = Path(scheduler)
    if scheduler.endswith(".json") or file.is_file():
        if not file.is_file():
            raise ClusterError(f"{scheduler}: no such scheduler file (from `dask scheduler "
                               "--scheduler-file`)")
        try:
            if file.stat().st_size > MAX_SCHEDULER_FILE_BYTES:
                raise ClusterError(f"{scheduler}: not a scheduler file (larger than "
                                   f"{MAX_SCHEDULER_FILE_BYTES >> 20} MB; {_FILE_HINT})")
            doc = json.loads(file.read_bytes().decode("utf-8"))
        except OSError as e:
            raise ClusterError(f"{scheduler}: cannot read the scheduler file "
                               f"({e.strerror or e})") from None
        except (ValueError, RecursionError):
            raise ClusterError(f"{scheduler}: not a scheduler file (not JSON; {_FILE_HINT})"
                               ) from None
        address = doc.get("address") if isinstance(doc, dict) else None
        if not isinstance(address, str) or not address.strip():
            raise ClusterError(f"{scheduler}: not a scheduler file (no \"address\"; "
                               f"{_FILE_HINT})")
        where = f"{scheduler}: the scheduler address {address[:80]!r}"
    else:
        address, where = scheduler, f"--scheduler {scheduler[:80]!r}"
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, loc = parse_address(address.strip(), strict=True)
        if scheme in ("tcp", "tls"):
            parse_host_port(loc)
    except (ValueError, TypeError):
        raise ClusterError(f"{where} is not a Dask address (expected e.g. "
                           "tcp://host:8786)") from None
    return address.strip()


def _probe(address: str, timeout_s: float) -> None:
    """Fail fast (ClusterError) when nothing listens at a tcp:// or tls:// `address`, before
    a `Client` exists: a Client whose start failed prints a traceback from its `__del__`
    and waits twice its timeout."""
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port

    scheme, loc = parse_address(address, strict=True)
    if scheme not in ("tcp", "tls"):
        return
    host, port = parse_host_port(loc)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as e:
        why = e.strerror or str(e) or type(e).__name__
        raise ClusterError(f"cannot reach the Dask scheduler at {address} within "
                           f"{timeout_s:g} s: {why}") from None


def _remote_runner(scheduler: str, *, timeout_s: float) -> DaskRunner:
    distributed = _distributed()
    address = scheduler_address(scheduler)
    _probe(address, timeout_s)
    try:
        client = distributed.Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as e:
        raise ClusterError(f"cannot reach the Dask scheduler at {scheduler} within "
                           f"{timeout_s:g} s: {e}") from None
    try:
        try:
            client.wait_for_workers(1, timeout=timeout_s)
        except TimeoutError:
            raise ClusterError(f"the Dask scheduler at {scheduler} has no workers (start "
                               f"some: dask worker {client.scheduler.address})") from None
        try:
            versions = set(client.run(_dynsurf_version).values())
        except ImportError as e:
            raise ClusterError(f"a worker of {scheduler} cannot import dynsurf ({e}): "
                               "install the same dynsurf on every worker") from None
        from dynsurf.version import __version__

        if versions - {__version__}:
            raise ClusterError(f"the workers of {scheduler} run dynsurf "
                               f"{', '.join(sorted(versions))}, this is {__version__}: "
                               "install the same version everywhere")
    except BaseException:
        client.close()
        raise
    n = len(client.nthreads())
    return DaskRunner(client, None, description=f"scheduler {scheduler}, {n} workers")


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity, else the machine's)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _memory_bytes() -> int | None:
    """The machine's physical memory, or None where it cannot be read."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def max_local_workers(memory_limit: str | int = DEFAULT_MEMORY_LIMIT) -> int:
    """The most local workers `--workers` may start: one per core (a single-threaded worker
    more than the cores only waits for one), and no more than the physical memory holds at
    `memory_limit` each; always at least 2 (a two-worker cluster is what the tests and
    benchmarks compare with the serial runner)."""
    limit = usable_cores()
    memory = _memory_bytes()
    if memory is not None:
        from dask.utils import parse_bytes

        try:
            per = parse_bytes(memory_limit) if isinstance(memory_limit, str) else int(memory_limit)
        except ValueError:  # "auto" and the like: no memory bound here
            per = 0
        if per > 0:
            limit = min(limit, memory // per)
    return max(2, int(limit))


def check_runner_args(workers: int | None, scheduler: str | None,
                      memory_limit: str | int = DEFAULT_MEMORY_LIMIT) -> None:
    """The checks of `--workers` / `--scheduler` (a verb runs them before any work): not
    both, at least one worker and no more than this machine holds (`max_local_workers`), an
    address, and the extra installed when a cluster is asked for."""
    if workers is not None and scheduler is not None:
        raise InvalidValueError("give --workers or --scheduler, not both")
    if workers is not None and workers < 1:
        raise InvalidValueError(f"--workers must be at least 1, got {workers}")
    if workers is not None and workers > 2:
        require_extra()  # the bound reads Dask's size parser
        most = max_local_workers(memory_limit)
        if workers > most:
            memory = _memory_bytes()
            held = f" and {memory / 1e9:.1f} GB of memory" if memory else ""
            raise InvalidValueError(
                f"--workers {workers}: this machine has {usable_cores()} core(s){held}, room "
                f"for at most {most} local workers (one core and {memory_limit} each); give "
                f"--workers {most} or fewer, or --scheduler for a larger cluster")
    if scheduler is not None and not scheduler.strip():
        raise InvalidValueError("--scheduler needs an address, e.g. tcp://host:8786")
    if scheduler is not None or (workers is not None and workers > 1):
        require_extra()
    if scheduler is not None:
        scheduler_address(scheduler.strip())  # a file or address that is none: refused now


def where_tasks_run(runner: TaskRunner) -> str:
    """Where a runner's tasks run, for an info line."""
    return runner.description if isinstance(runner, DaskRunner) else "in this process"


@contextmanager
def open_runner(workers: int | None = None, scheduler: str | None = None, *,
                memory_limit: str | int = DEFAULT_MEMORY_LIMIT, dashboard: bool = False,
                timeout_s: float | None = None,
                allowed_failures: int = ALLOWED_FAILURES,
                on_tasks: TasksListener | None = None,
                cluster_of_one: bool = False) -> Iterator[TaskRunner]:
    """The runner for `--workers N` / `--scheduler ADDRESS` (neither, or one worker: in this
    process).

    - `workers=N` (N >= 2): a local Dask cluster of N worker processes, one thread each,
      each restarted by its nanny past `memory_limit` (bytes or "2GB"); no dashboard unless
      `dashboard`; stopped when the context exits, also on an error or Ctrl-C.
    - `scheduler`: a running scheduler's address (`tcp://host:8786`) or its scheduler file
      (`*.json`); reached within `timeout_s` (default `CONNECT_TIMEOUT_S`) or a
      `ClusterError` naming it. The cluster is
      left running on exit. Its workers need the same dynsurf installed, and a filesystem
      shared with this machine for the dataset and any work directory.

    `on_tasks(label, done, total)` hears the progress of every map (the CLI draws a
    tasks-done bar with the expected finish from it). `cluster_of_one` makes `workers=1` a
    local cluster of one worker process too (benchmarks compare 1 and 2 workers).
    """
    check_runner_args(workers, scheduler, memory_limit)
    if allowed_failures < 1:
        raise InvalidValueError(f"allowed_failures must be at least 1, got {allowed_failures}")
    if scheduler is None and (workers is None or (workers == 1 and not cluster_of_one)):
        yield SerialRunner(on_tasks)
        return
    if scheduler is not None:
        runner = _remote_runner(scheduler.strip(), timeout_s=CONNECT_TIMEOUT_S
                                if timeout_s is None else timeout_s)
        runner.on_tasks = on_tasks
    else:
        assert workers is not None
        runner = _local_runner(workers, memory_limit=memory_limit, dashboard=dashboard,
                               allowed_failures=allowed_failures)
        runner.on_tasks = on_tasks
    try:
        yield runner
    finally:
        runner.close()

