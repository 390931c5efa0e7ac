"""Ctrl-C in the middle of `dynsurf import --append` leaves the dataset as it was."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dynsurf.data.formats import write_sequence
from dynsurf.data.importer import import_motions
from tests.data.io_fixtures import leftovers, mesh, snapshot, write_obj_folder

pytestmark = pytest.mark.slow


def test_interrupted_append_keeps_dataset(tmp_path: Path) -> None:
    v, f = mesh("dense", 8)
    frames = tmp_path / "frames"
    paths = write_obj_folder(frames, v, f)
    # 300 OBJ frames (synthetic, 10,000 vertices, repeated): a pool read of ~1 s
    for t in range(len(v), 300):
        (frames / f"mesh_{t}.obj").write_bytes(paths[t % len(v)].read_bytes())
    (a,) = write_sequence(tmp_path / "a.npz", v[:5], f, "npz")
    ds = tmp_path / "ds"
    import_motions([a], ds)
    before = snapshot(ds)
    p = subprocess.Popen(
        [sys.executable, "-m", "dynsurf.cli", "import", str(frames), "-o", str(ds), "--append",
         "--workers", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # wait until it is reading (a hidden working copy of the dataset exists), then Ctrl-C
    deadline = time.monotonic() + 60
    while not leftovers(tmp_path) and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert p.poll() is None, "import finished before it could be interrupted"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err  # typer maps KeyboardInterrupt to exit code 130
    assert snapshot(ds) == before
    assert leftovers(tmp_path) == []


def test_ctrl_c_turned_into_another_error_is_still_an_interruption(tmp_path: Path) -> None:
    """numpy's file reader turns a KeyboardInterrupt that lands inside it into a TypeError
    (the way the test above once failed): the CLI still ends as "interrupted", exit 130."""
    script = (
        "import os, signal\n"
        "import dynsurf.cli as cli\n"
        "def app():\n"
        "    try:\n"
        "        os.kill(os.getpid(), signal.SIGINT)\n"
        "        signal.pause()\n"
        "    except KeyboardInterrupt:\n"
        "        raise TypeError('expected str, bytes or os.PathLike object, not BufferedReader')\n"
        "cli.app = app\n"
        "cli.main()\n"
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=60, cwd=tmp_path)
    assert r.returncode == 130, r.stderr
    assert r.stderr.strip() == "interrupted"


def test_a_real_type_error_is_not_an_interruption(tmp_path: Path) -> None:
    """Without a signal, the same error is a bug and keeps its traceback."""
    script = (
        "import dynsurf.cli as cli\n"
        "def app():\n"
        "    raise TypeError('a bug')\n"
        "cli.app = app\n"
        "cli.main()\n"
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=60, cwd=tmp_path)
    assert r.returncode == 1
    assert "Traceback" in r.stderr and "TypeError: a bug" in r.stderr


def test_a_lost_ctrl_c_commits_nothing(tmp_path: Path) -> None:
    """A KeyboardInterrupt raised while a `__del__` runs is only printed ("Exception ignored
    in ..."), and the work would go on to commit its output: after a Ctrl-C no atomic write
    commits, whatever became of the exception (exit 130, nothing written)."""
    target = tmp_path / "out.bin"
    script = (
        "import os, signal, time\n"
        "import dynsurf.cli as cli\n"
        "from dynsurf.atomic import atomic_write_bytes\n"
        "class Swallows:\n"
        "    def __del__(self):\n"
        "        os.kill(os.getpid(), signal.SIGINT)\n"
        "        time.sleep(0.5)  # the handler runs in here: its exception is lost\n"
        "def app():\n"
        "    x = Swallows()\n"
        "    del x\n"
        f"    atomic_write_bytes({str(target)!r}, b'data')\n"
        "cli.app = app\n"
        "cli.main()\n"
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=60, cwd=tmp_path)
    assert "Exception ignored" in r.stderr  # the interrupt really was swallowed on the way
    assert r.returncode == 130, r.stderr
    assert r.stderr.strip().endswith("interrupted")
    assert sorted(tmp_path.iterdir()) == []  # no output, no temporary
