"""Concurrent and interrupted writers, with real `dynsurf import` processes: two appends to one
dataset both land (the dataset's writer lock), SIGTERM unwinds like Ctrl-C and leaves no
temporaries, and the temporaries of a `kill -9`ed writer are removed by the next write."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from dynsurf.data.dataset import Dataset
from dynsurf.data.formats import write_sequence
from dynsurf.data.importer import import_motions
from dynsurf.locking import stale_temporaries, writer_lock
from tests.data.io_fixtures import leftovers, mesh, snapshot, write_obj_folder

pytestmark = pytest.mark.slow

FRAMES = 200  # OBJ frames of a 10,000-vertex mesh: most of a second of reading


def slow_folder(folder: Path, frames: int = FRAMES) -> Path:
    """An OBJ folder of `frames` frames (8 distinct ones repeated: writing stays fast)."""
    v, f = mesh("dense", 8)
    paths = write_obj_folder(folder, v, f)
    for t in range(len(v), frames):
        (folder / f"mesh_{t}.obj").write_bytes(paths[t % len(v)].read_bytes())
    return folder


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    v, f = mesh("dense", 5)
    (a,) = write_sequence(tmp_path / "a.npz", v, f, "npz")
    ds = tmp_path / "ds"
    import_motions([a], ds)
    return ds


def start_import(*args: str | Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "dynsurf.cli", "import", *map(str, args)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))


def wait_for_working_copy(ds: Path, proc: subprocess.Popen[str]) -> list[Path]:
    """Wait until `proc` has its hidden working copy of `ds` (a `.ds.XXXXXXXX.tmp`)."""
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        tmp = stale_temporaries(ds)
        if tmp:
            return tmp
        time.sleep(0.01)
    raise AssertionError(f"no working copy appeared (exit {proc.poll()})")


def test_two_concurrent_appends_both_land(dataset: Path, tmp_path: Path) -> None:
    a = slow_folder(tmp_path / "left")
    b = tmp_path / "right"
    b.mkdir()
    for p in a.iterdir():
        os.link(p, b / p.name)
    procs = [start_import(src, "-o", dataset, "--append", "--workers", "1") for src in (a, b)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
    assert sorted(Dataset.open(dataset).motion_names) == ["a", "left", "right"]
    for name in ("left", "right"):
        assert len(Dataset.open(dataset).motion(name)) == FRAMES
    assert leftovers(tmp_path) == []


def test_a_writer_waits_for_the_one_holding_the_lock(dataset: Path, tmp_path: Path) -> None:
    v, f = mesh("dense", 6, start=20)
    (extra,) = write_sequence(tmp_path / "extra.npz", v, f, "npz")
    before = snapshot(dataset)
    chunks: list[str] = []
    with writer_lock(dataset):
        proc = start_import(extra, "-o", dataset, "--append")
        assert proc.stderr is not None
        fd = proc.stderr.fileno()

        def pump() -> None:
            while data := os.read(fd, 4096):
                chunks.append(data.decode("utf-8", "replace"))

        reader = threading.Thread(target=pump, daemon=True)
        reader.start()
        deadline = time.monotonic() + 60
        while "waiting for" not in "".join(chunks) and proc.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "".join(chunks)
        assert snapshot(dataset) == before  # it waits for the lock, writing nothing
    assert proc.wait(timeout=120) == 0, "".join(chunks)
    reader.join(timeout=10)
    assert (f"waiting for another dynsurf process writing in {tmp_path} (for ds)"
            in "".join(chunks))
    assert "extra" in Dataset.open(dataset).motion_names
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("workers", ["1", "2"])
def test_sigterm_unwinds_like_ctrl_c_and_leaves_nothing(dataset: Path, tmp_path: Path,
                                                        workers: str) -> None:
    frames = slow_folder(tmp_path / "frames")
    before = snapshot(dataset)
    proc = start_import(frames, "-o", dataset, "--append", "--workers", workers)
    wait_for_working_copy(dataset, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert snapshot(dataset) == before
    assert leftovers(tmp_path) == []


def test_the_next_write_removes_what_a_killed_writer_left(dataset: Path, tmp_path: Path,
                                                          capfd: pytest.CaptureFixture[str]
                                                          ) -> None:
    frames = slow_folder(tmp_path / "frames")
    before = snapshot(dataset)
    proc = start_import(frames, "-o", dataset, "--append", "--workers", "1")
    wait_for_working_copy(dataset, proc)
    time.sleep(0.1)
    proc.kill()
    proc.communicate(timeout=60)
    stale = stale_temporaries(dataset)
    assert len(stale) == 1 and stale[0].is_dir()  # what kill -9 leaves: the working copy
    assert snapshot(dataset) == before  # the dataset itself was never touched
    capfd.readouterr()
    v, f = mesh("dense", 4, start=50)
    (more,) = write_sequence(tmp_path / "more.npz", v, f, "npz")
    import_motions([more], dataset, append=True)
    assert f"removed 1 stale temporary of an interrupted write of {dataset}: {stale[0].name}" \
        in capfd.readouterr().err
    assert leftovers(tmp_path) == []
    got = Dataset.open(dataset)
    assert got.motion_names == ["a", "more"]
    np.testing.assert_allclose(got.motion("more").captured(), v, atol=1e-5)


def test_the_lock_is_reentrant_in_a_thread_exclusive_across_threads(tmp_path: Path) -> None:
    out = tmp_path / "out"
    order: list[str] = []
    waited: list[str] = []
    with writer_lock(out):
        with writer_lock(tmp_path / "other-output"):  # the same thread again, same place
            order.append("nested")

        def other() -> None:
            with writer_lock(out, on_wait=lambda p: waited.append(p.name)):
                order.append("other")

        t = threading.Thread(target=other)
        t.start()
        t.join(timeout=0.5)
        assert t.is_alive() and waited == ["out"]  # the other thread waits for this one
        order.append("first")
    t.join(timeout=10)
    assert order == ["nested", "first", "other"]
    assert leftovers(tmp_path) == []  # no lock file, nothing left behind
