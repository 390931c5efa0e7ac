"""The scale-out flags of `dynsurf graph` and `dynsurf train` (--workers, --scheduler, --tile,
--work-dir): checked before any work, one clear error each; the work directory's rules."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.cluster import ClusterError
from dynsurf.errors import InputError, OutputError
from dynsurf.graph.workdir import default_work_dir, work_directory

REPO = Path(__file__).resolve().parents[1]
VERBS = [["graph", "@M", "-o", "@G"], ["train", "@D", "-o", "@M"]]


def _invoke(tmp_path: Path, args: list[str]) -> BaseException | None:
    res = CliRunner().invoke(app, [a.replace("@", f"{tmp_path}/") for a in args])
    assert res.exit_code != 0, res.output
    return res.exception


@pytest.mark.parametrize("verb", VERBS, ids=["graph", "train"])
@pytest.mark.parametrize("flags, message", [
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"], "not both"),
    (["--workers", "0"], "--workers must be at least 1, got 0"),
    (["--workers", "-3"], "--workers must be at least 1, got -3"),
    (["--scheduler", " "], "--scheduler needs an address"),
])
def test_bad_runner_flags_are_refused_before_any_work(tmp_path: Path, verb: list[str],
                                                      flags: list[str], message: str) -> None:
    e = _invoke(tmp_path, [*verb, *flags])
    assert isinstance(e, InputError) and message in str(e)
    assert sorted(tmp_path.iterdir()) == []  # nothing was made


@pytest.mark.parametrize("verb", VERBS, ids=["graph", "train"])
@pytest.mark.parametrize("content, message", [
    ("garbage", "not a scheduler file (not JSON"),
    ("{}", 'not a scheduler file (no "address"'),
    ("[1,2]", 'not a scheduler file (no "address"'),
    ('{"address": "nonsense"}', "the scheduler address 'nonsense' is not a Dask address"),
])
def test_a_malformed_scheduler_file_is_one_error_at_once(
        tmp_path: Path, verb: list[str], content: str, message: str) -> None:
    """Dask itself ends in an AssertionError traceback after its timeouts."""
    pytest.importorskip("distributed")
    file = tmp_path / "scheduler.json"
    file.write_text(content)
    t0 = time.monotonic()
    e = _invoke(tmp_path, [*verb, "--scheduler", str(file)])
    assert isinstance(e, ClusterError) and str(file) in str(e) and message in str(e), e
    assert time.monotonic() - t0 < 5
    assert sorted(tmp_path.iterdir()) == [file]


@pytest.mark.parametrize("verb", VERBS, ids=["graph", "train"])
def test_a_scheduler_that_is_no_address_is_one_error_at_once(tmp_path: Path,
                                                             verb: list[str]) -> None:
    pytest.importorskip("distributed")
    e = _invoke(tmp_path, [*verb, "--scheduler", "garbage"])
    assert isinstance(e, ClusterError) and "'garbage' is not a Dask address" in str(e), e


@pytest.mark.parametrize("verb", VERBS, ids=["graph", "train"])
def test_more_workers_than_the_machine_holds_are_refused_before_any_work(
        tmp_path: Path, verb: list[str]) -> None:
    """`--workers 1000` on two cores started 62 processes and 2 GB within 29 s."""
    pytest.importorskip("distributed")
    from dynsurf.cluster import max_local_workers

    most = max_local_workers()
    assert 2 <= most <= max(2, os.cpu_count() or 1)
    e = _invoke(tmp_path, [*verb, "--workers", str(most + 1)])
    assert isinstance(e, InputError), e
    assert f"room for at most {most} local workers" in str(e), e
    assert sorted(tmp_path.iterdir()) == []


def test_train_refuses_more_torch_threads_than_cores(tmp_path: Path) -> None:
    from dynsurf.cluster import usable_cores

    most = max(2, usable_cores())
    e = _invoke(tmp_path, ["train", "@D", "-o", "@M", "--threads", str(most + 1)])
    assert isinstance(e, InputError) and f"give --threads {most} or fewer" in str(e), e
    assert sorted(tmp_path.iterdir()) == []


def test_import_refuses_more_reader_processes_than_cores(tmp_path: Path) -> None:
    from dynsurf.cluster import usable_cores

    most = max(2, usable_cores())
    e = _invoke(tmp_path, ["import", "@in", "-o", "@ds", "--workers", str(most + 1)])
    assert isinstance(e, InputError) and f"give --workers {most} or fewer" in str(e), e
    assert sorted(tmp_path.iterdir()) == []


@pytest.mark.parametrize("codec", ["ae", "paper"])
@pytest.mark.parametrize("flags", [["--workers", "2"], ["--scheduler", "tcp://h:8786"]])
def test_a_torch_codec_on_workers_is_sent_to_torchrun(tmp_path: Path, codec: str,
                                                      flags: list[str]) -> None:
    """The torch codecs scale with DDP under torchrun, not on Dask workers: one error
    saying so, before anything is opened or made."""
    e = _invoke(tmp_path, ["train", "@DS", "-o", "@M", "--codec", codec, *flags])
    assert isinstance(e, InputError) and "torchrun" in str(e) and codec in str(e)
    assert sorted(tmp_path.iterdir()) == []


def test_a_negative_tile_is_refused(tmp_path: Path) -> None:
    e = _invoke(tmp_path, ["graph", "@M", "-o", "@G", "--tile", "-1"])
    assert isinstance(e, InputError) and "--tile must be at least 0, got -1" in str(e)


@pytest.mark.parametrize("verb", VERBS, ids=["graph", "train"])
@pytest.mark.parametrize("flags", [["--workers", "2"], ["--scheduler", "tcp://h:8786"]])
def test_without_the_extra_a_cluster_flag_says_what_to_install(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, verb: list[str],
        flags: list[str]) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # what `import` sees when absent
    e = _invoke(tmp_path, [*verb, *flags])
    assert isinstance(e, ClusterError) and "pip install 'dynsurf[cluster]'" in str(e)
    assert sorted(tmp_path.iterdir()) == []


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("verb", ["graph", "train"])
def test_an_unreachable_scheduler_is_one_error_naming_it(
        low_res_sample: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        verb: str) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr("dynsurf.cluster.CONNECT_TIMEOUT_S", 1.0)
    address = f"tcp://127.0.0.1:{_free_port()}"
    out = tmp_path / "out"
    e = _invoke(tmp_path, [verb, str(low_res_sample), "-o", str(out), "--scheduler", address])
    assert isinstance(e, ClusterError), e
    assert f"cannot reach the Dask scheduler at {address} within 1 s" in str(e)
    assert sorted(tmp_path.iterdir()) == []  # no output, no work directory


def test_the_scheduler_work_directory_is_hidden_beside_the_output_and_removed(
        tmp_path: Path) -> None:
    out = tmp_path / "g"
    assert default_work_dir(out) == tmp_path / ".g.work"
    with work_directory(None, out, remote=True) as work:
        assert work == tmp_path / ".g.work" and work.is_dir()
    assert not (tmp_path / ".g.work").exists()
    with work_directory(None, out, remote=False) as local:  # local workers: system temp
        assert local is None


def test_a_given_work_directory_is_kept_and_others_files_are_never_removed(
        tmp_path: Path) -> None:
    given = tmp_path / "scratch"
    given.mkdir()
    with work_directory(given, tmp_path / "g", remote=True) as work:
        assert work == given
    assert given.is_dir()
    made = tmp_path / "new"
    with work_directory(made, tmp_path / "g", remote=False) as work:
        assert work is not None
        (work / "someone-elses").touch()  # not empty at the end: left as it is
    assert (made / "someone-elses").exists()


def test_a_bad_work_directory_is_one_error(tmp_path: Path) -> None:
    (tmp_path / "file").touch()
    with pytest.raises(OutputError, match="must be a directory"), \
            work_directory(tmp_path / "file", tmp_path / "g", remote=False):
        pass
    with pytest.raises(OutputError, match="cannot be inside the graph"), \
            work_directory(tmp_path / "g" / "w", tmp_path / "g", remote=False):
        pass
    with pytest.raises(OutputError), \
            work_directory(tmp_path / "file" / "w", tmp_path / "g", remote=False):
        pass
    with pytest.raises(OutputError, match="parent folder does not exist"), \
            work_directory(tmp_path / "no" / "w", tmp_path / "g", remote=False):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # nothing was made


def _alive(pid: int) -> bool:
    psutil = pytest.importorskip("psutil")
    try:
        return bool(psutil.Process(pid).status() != psutil.STATUS_ZOMBIE)
    except psutil.NoSuchProcess:
        return False


@pytest.mark.slow
def test_ctrl_c_during_a_graph_build_on_workers_exits_130_leaving_no_workers(
        low_res_sample: Path, tmp_path: Path) -> None:
    """SIGINT to the process group (a terminal's Ctrl-C) mid-build of a tiled build on two
    local workers: "interrupted", exit 130, no graph, no worker process left."""
    psutil = pytest.importorskip("psutil")
    pytest.importorskip("distributed")
    scratch = tmp_path / "tmp"  # the workers' scratch space goes under TMPDIR
    scratch.mkdir()
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "NO_COLOR": "1",
           "TMPDIR": str(scratch)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "dynsurf.cli", "graph", str(low_res_sample), "-o",
         str(tmp_path / "g"), "--workers", "2", "--tile", "16"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=True)
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(workers) < 2:  # the workers are up
            time.sleep(0.2)
            try:
                kids = psutil.Process(proc.pid).children(recursive=True)
            except psutil.NoSuchProcess:
                break
            workers = {k.pid for k in kids if "resource_tracker" not in " ".join(k.cmdline())}
        assert len(workers) >= 2, proc.communicate()[1]
        time.sleep(1.0)  # into the build
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and "interrupted" in err, err
    assert "Traceback" not in err, err
    assert not (tmp_path / "g").exists()
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers), "worker processes outlived Ctrl-C"
    left = [p for p in scratch.iterdir() if "dask" in p.name]
    assert not left, f"Dask scratch folders left after Ctrl-C: {left}"



@pytest.mark.slow
def test_only_the_cluster_module_imports_dask() -> None:
    """The extra is optional and the engine one choice: dask and distributed are imported in
    dynsurf/cluster.py alone (lazily), never by a stage or a verb."""
    import ast

    import dynsurf

    src = Path(dynsurf.__file__).parent
    found = []
    for path in sorted(src.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module] if isinstance(node, ast.ImportFrom) and node.module
                     and node.level == 0 else [])
            found += [(path.relative_to(src).as_posix(), n) for n in names
                      if n.split(".")[0] in ("dask", "distributed")]
    assert found and {p for p, _ in found} == {"cluster.py"}, found
