"""The task runners (dynsurf.cluster): the serial default and the Dask runner give the same
results; a killed worker's task is rerun; a raising task fails the map and cancels the rest;
Ctrl-C leaves no worker processes behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dynsurf.cluster import SerialRunner, TaskRunner, open_runner
from dynsurf.errors import InvalidValueError
from tests import _cluster_tasks as tasks

pytest.importorskip("distributed", reason="the cluster extra (dask[distributed]) is needed")
psutil = pytest.importorskip("psutil")  # a dependency of distributed

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dask2() -> Iterator[TaskRunner]:
    """One 2-worker local cluster shared by the tests of this module (a start costs seconds)."""
    with open_runner(workers=2) as runner:
        yield runner


def _children(of: int | None = None, only: str = "") -> set[int]:
    """The descendants of process `of` (default: this one) whose command line holds `only`,
    less multiprocessing's resource tracker (one per interpreter, started with the first
    worker, ended with its process)."""
    out = set()
    for p in psutil.Process(of).children(recursive=True):
        try:
            cmd = " ".join(p.cmdline())
        except psutil.Error:  # gone meanwhile
            continue
        if "resource_tracker" not in cmd and only in cmd:
            out.add(p.pid)
    return out


def _gone(pids: set[int], within_s: float = 10.0) -> set[int]:
    """The pids of `pids` still alive after waiting up to `within_s` for them to exit."""
    deadline = time.monotonic() + within_s
    while True:
        alive = {p for p in pids if _alive(p)}
        if not alive or time.monotonic() >= deadline:
            return alive
        time.sleep(0.1)


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


@pytest.mark.slow
def test_dask_runner_gives_the_serial_results(dask2: TaskRunner) -> None:
    items = [(seed, 1000 + seed) for seed in range(12)]
    serial = dict(SerialRunner().map_unordered(tasks.seeded_sum, items, label="toy"))
    heard: list[tuple[int, int]] = []
    dist = dict(dask2.map_unordered(tasks.seeded_sum, items, label="toy",
                                    progress=lambda d, n: heard.append((d, n))))
    assert dask2.workers == 2
    assert dist == serial and sorted(dist) == list(range(12))
    assert heard[0] == (0, 12) and heard[-1] == (12, 12)
    assert [d for d, _ in heard] == list(range(13))


@pytest.mark.slow
def test_an_empty_map_yields_nothing(dask2: TaskRunner) -> None:
    assert list(dask2.map_unordered(tasks.seeded_sum, [], label="none")) == []


@pytest.mark.slow
def test_share_reaches_tasks_inside_tuples_and_dicts(dask2: TaskRunner) -> None:
    data = np.arange(40 * 1000, dtype=np.float64).reshape(40, 1000)
    want = data.sum(axis=1)
    handle = dask2.share(data)
    assert not isinstance(handle, np.ndarray)  # a handle, not the array travelling each time
    by_tuple = dict(dask2.map_unordered(tasks.shared_row, [(handle, i) for i in range(40)],
                                        label="rows"))
    by_dict = dict(dask2.map_unordered(tasks.shared_row_from_dict,
                                       [{"data": handle, "i": i} for i in range(40)],
                                       label="rows"))
    np.testing.assert_array_equal([by_tuple[i] for i in range(40)], want)
    np.testing.assert_array_equal([by_dict[i] for i in range(40)], want)
    # a list value stays whole (scatter would otherwise split it into one handle per element)
    rows = dask2.share([float(x) for x in want])
    got = dict(dask2.map_unordered(tasks.shared_len, [(rows, i) for i in range(3)],
                                   label="rows"))
    assert got == {0: 40, 1: 40, 2: 40}
    serial = SerialRunner()
    assert serial.share(data) is data


@pytest.mark.slow
def test_a_killed_worker_is_replaced_and_its_task_rerun(dask2: TaskRunner,
                                                        tmp_path: Path) -> None:
    marker = tmp_path / "killed"
    items = [(str(marker), i, 5, 0.1) for i in range(16)]
    undisturbed = [(str(tmp_path / "absent"), i, -1, 0.0) for i in range(16)]
    want = dict(SerialRunner().map_unordered(tasks.dies_once, undisturbed, label="toy"))
    got = dict(dask2.map_unordered(tasks.dies_once, items, label="tiles"))
    assert marker.exists(), "the victim task never ran"
    killed = int(marker.read_text())
    assert not _gone({killed}, within_s=0), "the victim's worker is still alive"
    assert got == want
    # the nanny replaced the worker: the cluster is whole again for the next map
    deadline = time.monotonic() + 30
    while dask2.workers < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert dask2.workers == 2


@pytest.mark.slow
def test_a_raising_task_fails_the_map_cancels_the_rest_and_closes_the_cluster(
        tmp_path: Path) -> None:
    before = _children()
    items = [(str(tmp_path), i) for i in range(12)]
    with (pytest.raises(InvalidValueError, match=r"capture\.npz, frame 7: this frame is bad"),
          open_runner(workers=2) as runner):
        workers = _children() - before
        assert len(workers) >= 2  # the worker processes (and their helpers)
        try:
            for _ in runner.map_unordered(tasks.raises_on_first, items, label="bad"):
                pass
        finally:
            time.sleep(1.5)  # uncancelled, all 11 others (0.2 s each, 2 at a time) end
            ran = len(list(tmp_path.glob("ran-*")))
    assert ran <= 4, f"{ran} of 11 tasks ran after the error: the rest were not cancelled"
    assert not _gone(workers), "worker processes outlived the runner"


_CTRL_C_SCRIPT = textwrap.dedent("""
        import sys, psutil
        from dynsurf.cluster import open_runner
        from tests._cluster_tasks import slow
        try:
            with open_runner(workers=2) as runner:
                kids = [p.pid for p in psutil.Process().children(recursive=True)]
                print("pids", *kids, flush=True)
                for i, _ in runner.map_unordered(slow, [(0.3, i) for i in range(200)],
                                                 label="slow"):
                    print("done", i, flush=True)
        except KeyboardInterrupt:
            sys.exit(130)
""")


@pytest.mark.slow
@pytest.mark.parametrize("when", ["mid-map", "while the workers start"])
def test_ctrl_c_stops_a_map_and_leaves_no_worker_processes(tmp_path: Path, when: str) -> None:
    """SIGINT to the whole process group (what a terminal's Ctrl-C does, so the workers get
    it too): exit 130, no traceback from any process, no worker left. The graph verb's own
    Ctrl-C test is in tests/test_cluster_cli.py (it needs build_graph to take the runner)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "src"), str(REPO)])}
    proc = subprocess.Popen([sys.executable, "-c", _CTRL_C_SCRIPT], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
                            start_new_session=True)
    pids: set[int] = set()
    try:
        assert proc.stdout is not None
        if when == "mid-map":
            first = proc.stdout.readline().split()
            assert first and first[0] == "pids", proc.stderr.read() if proc.stderr else ""
            pids = {int(p) for p in first[1:]}
            assert proc.stdout.readline().startswith("done")
        else:  # as soon as both worker processes exist, before they are up
            deadline = time.monotonic() + 60
            while len(pids) < 2 and time.monotonic() < deadline and proc.poll() is None:
                pids = _children(of=proc.pid, only="spawn_main")
            assert len(pids) >= 2
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    assert not _gone(pids), "worker processes outlived Ctrl-C"


@pytest.mark.slow
def test_a_running_scheduler_is_used_and_left_running(dask2: TaskRunner) -> None:
    from dynsurf.cluster import DaskRunner

    assert isinstance(dask2, DaskRunner)
    items = [(seed, 50) for seed in range(4)]
    with open_runner(scheduler=dask2.address) as remote:
        assert remote.workers == 2
        got = dict(remote.map_unordered(tasks.seeded_sum, items, label="remote"))
    assert got == dict(SerialRunner().map_unordered(tasks.seeded_sum, items, label="toy"))
    assert dict(dask2.map_unordered(tasks.seeded_sum, items, label="after")) == got


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_an_unreachable_scheduler_is_one_clear_error() -> None:
    from dynsurf.cluster import ClusterError

    address = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.monotonic()
    with pytest.raises(ClusterError, match=f"cannot reach the Dask scheduler at {address} "
                                           r"within 1 s"), \
            open_runner(scheduler=address, timeout_s=1):
        pass
    assert time.monotonic() - t0 < 30  # gave up at the timeout, did not hang


def test_a_missing_scheduler_file_is_named(tmp_path: Path) -> None:
    from dynsurf.cluster import ClusterError

    with pytest.raises(ClusterError, match="no such scheduler file"), \
            open_runner(scheduler=str(tmp_path / "scheduler.json")):
        pass


@pytest.mark.parametrize("kw, message", [
    ({"workers": 2, "scheduler": "tcp://x:1"}, "not both"),
    ({"workers": 0}, "at least 1, got 0"),
    ({"scheduler": "  "}, "needs an address"),
])
def test_bad_runner_arguments(kw: dict[str, Any], message: str) -> None:
    with pytest.raises(InvalidValueError, match=message), open_runner(**kw):
        pass


def test_without_the_extra_a_cluster_is_one_error_naming_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from dynsurf.cluster import ClusterError

    monkeypatch.setitem(sys.modules, "distributed", None)  # what `import` sees when absent
    with pytest.raises(ClusterError, match=r"pip install 'dynsurf\[cluster\]'"), \
            open_runner(workers=2):
        pass
    with open_runner(workers=1) as serial:  # the default needs no extra
        assert isinstance(serial, SerialRunner)


def test_a_runners_maps_draw_a_tasks_done_bar_with_the_expected_finish(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import io
    import re

    from dynsurf.progress import bars, set_quiet

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    stderr = Terminal()
    monkeypatch.setattr(sys, "stderr", stderr)
    monkeypatch.setenv("NO_COLOR", "1")
    set_quiet(False)
    with bars() as shown:
        runner = SerialRunner(on_tasks=shown.counter())
        list(runner.map_unordered(time.sleep, [0.05] * 6, label="tiles"))
    text = stderr.getvalue()
    assert "tiles: tasks" in text and "6/6" in text
    assert re.search(r"eta \d+:\d\d:\d\d", text), text


@pytest.mark.slow
def test_a_task_that_kills_every_worker_fails_the_map_naming_it() -> None:
    from dynsurf.cluster import ClusterError

    # allowed_failures=1: a second death ends the task (and a task queued on the same
    # worker may go with it: hence the local default of 10)
    with pytest.raises(ClusterError, match=r"poison: task \d of 4 was lost with every worker "
                                           r"that ran it .*out of memory\? each local worker "
                                           r"may use 2GB"), \
            open_runner(workers=2, allowed_failures=1) as runner:
        list(runner.map_unordered(tasks.always_dies, list(range(4)), label="poison"))


@pytest.mark.slow
def test_workers_of_another_dynsurf_version_are_refused(dask2: TaskRunner,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    from dynsurf import __version__
    from dynsurf.cluster import ClusterError, DaskRunner

    assert isinstance(dask2, DaskRunner)
    # the workers import the real one
    monkeypatch.setattr("dynsurf.version.__version__", "0.0.0-this")
    with pytest.raises(ClusterError, match=f"run dynsurf {__version__}, this is 0.0.0-this"), \
            open_runner(scheduler=dask2.address):
        pass


@pytest.mark.slow
def test_a_scheduler_without_workers_is_one_error() -> None:
    import distributed

    from dynsurf.cluster import ClusterError

    with (distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp://",
                                   host="127.0.0.1", dashboard_address=None) as empty,
          pytest.raises(ClusterError, match=f"{empty.scheduler_address} has no workers"),
          open_runner(scheduler=empty.scheduler_address, timeout_s=1)):
        pass


@pytest.mark.slow
def test_workers_end_with_a_parent_killed_outright(tmp_path: Path) -> None:
    """SIGKILL (no cleanup at all, like the OOM killer) of the process that started the
    cluster: its workers notice and exit, none is orphaned."""
    script = textwrap.dedent("""
        import time, psutil
        from dynsurf.cluster import open_runner
        with open_runner(workers=2) as runner:
            print(*[p.pid for p in psutil.Process().children(recursive=True)], flush=True)
            time.sleep(120)
    """)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "src"), str(REPO)])}
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env=env, cwd=tmp_path)
    try:
        assert proc.stdout is not None
        pids = {int(p) for p in proc.stdout.readline().split()}
        assert len(pids) >= 2
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert not _gone(pids, within_s=20), "worker processes outlived their killed parent"
