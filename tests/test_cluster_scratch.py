"""The local workers' scratch folders (dynsurf.cluster.claim_scratch): a driver killed by
`kill -9` cannot clean up, so the next run removes its folder -- only where the folder is
provably dynsurf's and its owner is dead; nothing else in the temporary folder is touched."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from dynsurf.cluster import claim_scratch, release_scratch, remove_stale_scratch

REPO = Path(__file__).resolve().parents[1]


def _start(code: str, tmp: Path) -> subprocess.Popen[str]:
    """A child Python running `code` with TMPDIR=`tmp`, in its own session (so a cleanup
    SIGKILL of its group also ends any worker it started); it prints its scratch folder
    and waits. Only SIGKILL is sent, which no inherited disposition (nohup's) can block."""
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "TMPDIR": str(tmp)}
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)


def _scratch_of(proc: subprocess.Popen[str]) -> Path:
    assert proc.stdout is not None
    line = proc.stdout.readline()  # blocks until the child printed (or died)
    if not line.strip():
        proc.kill()
        raise AssertionError(f"the child printed no scratch folder: {proc.communicate()[1]}")
    return Path(line.strip())


def _kill_9(proc: subprocess.Popen[str]) -> None:
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL


def _end_group(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.kill()
    with contextlib.suppress(ProcessLookupError):  # the group has ended already
        os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)


def _ours(tmp: Path) -> list[str]:
    return sorted(p.name for p in tmp.iterdir() if p.name.startswith("dynsurf-dask-"))


def test_a_kill_9_local_cluster_driver_s_scratch_is_removed_by_the_next_run(
        tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    driver = """
        import sys, time
        from dynsurf.cluster import open_runner
        with open_runner(workers=2) as runner:
            print(runner._scratch, flush=True)
            %s
    """
    first = _start(driver % "time.sleep(600)", tmp)
    try:
        scratch = _scratch_of(first)
        assert scratch.parent == tmp and scratch.is_dir()
        _kill_9(first)
    finally:
        _end_group(first)
    assert _ours(tmp) == [scratch.name]  # a dead driver cannot clean up after itself
    second = _start(driver % "pass", tmp)  # the next run, which exits normally
    try:
        mine = _scratch_of(second)
        second.wait(timeout=120)
    finally:
        _end_group(second)
    assert second.returncode == 0
    assert mine != scratch
    assert _ours(tmp) == []  # the dead one's swept, its own removed on close


def test_only_a_dead_owners_folder_that_is_provably_ours_is_swept(tmp_path: Path) -> None:
    holder = """
        import time
        from dynsurf.cluster import claim_scratch
        print(claim_scratch(), flush=True)
        time.sleep(600)
    """
    live, dead = _start(holder, tmp_path), _start(holder, tmp_path)
    try:
        live_dir, dead_dir = _scratch_of(live), _scratch_of(dead)
        _kill_9(dead)
        mark = json.loads((dead_dir / ".dynsurf-owner.lock").read_text())
        assert mark["kind"] == "dynsurf-dask-scratch" and mark["pid"] == dead.pid
        (dead_dir / "spill.bin").write_bytes(b"x")  # whatever the workers left
        # look-alikes that are not provably ours: no owner file, a foreign owner file, an
        # owner file that is a link to a real one, a link to a stale folder, a plain file
        bare = tmp_path / "dynsurf-dask-aaaaaaaa"
        bare.mkdir()
        foreign = tmp_path / "dynsurf-dask-bbbbbbbb"
        foreign.mkdir()
        (foreign / ".dynsurf-owner.lock").write_text('{"kind": "someone-else"}')
        linked_owner = tmp_path / "dynsurf-dask-cccccccc"
        linked_owner.mkdir()
        elsewhere = tmp_path / "elsewhere"
        elsewhere.mkdir()
        (elsewhere / "owner").write_text('{"kind": "dynsurf-dask-scratch"}')
        (linked_owner / ".dynsurf-owner.lock").symlink_to(elsewhere / "owner")
        stale_copy = elsewhere / "stale"
        stale_copy.mkdir()
        (stale_copy / ".dynsurf-owner.lock").write_text('{"kind": "dynsurf-dask-scratch"}')
        (tmp_path / "dynsurf-dask-dddddddd").symlink_to(stale_copy)
        (tmp_path / "dynsurf-dask-eeeeeeee").write_text('{"kind": "dynsurf-dask-scratch"}')
        odd_name = tmp_path / "dynsurf-dask-x"  # not mkdtemp's name
        odd_name.mkdir()
        (odd_name / ".dynsurf-owner.lock").write_text('{"kind": "dynsurf-dask-scratch"}')
        dask_own = tmp_path / "dask-scratch-space"
        dask_own.mkdir()

        before = sorted(p.name for p in tmp_path.iterdir())
        assert remove_stale_scratch(tmp_path) == [dead_dir]
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
            set(before) - {dead_dir.name})
        assert (live_dir / ".dynsurf-owner.lock").is_file()  # a live driver's: kept
        assert (stale_copy / ".dynsurf-owner.lock").is_file()  # never followed a link
        assert (elsewhere / "owner").is_file()
        assert remove_stale_scratch(tmp_path) == []  # nothing more, however often it runs
    finally:
        _end_group(live)
        _end_group(dead)
    assert remove_stale_scratch(tmp_path) == [live_dir]  # its owner has died now


def test_a_claimed_folder_is_held_until_released(tmp_path: Path) -> None:
    scratch = claim_scratch(tmp_path)
    try:
        assert scratch.parent == tmp_path and scratch.is_dir()
        assert remove_stale_scratch(tmp_path) == []  # this process holds it
        other = claim_scratch(tmp_path)
        assert other != scratch and scratch.is_dir()
        release_scratch(other)
    finally:
        release_scratch(scratch)
    assert list(tmp_path.iterdir()) == []
