"""One writer at a time per output, and the leftovers of dead writers cleaned on the next write.

Every write through `dynsurf.atomic` (and every read-modify-write such as
`Dataset.extend`) holds `writer_lock(path)`: an exclusive `fcntl.flock` on the sibling file
`.NAME.lock` (it holds the writer's PID, for the message a waiting writer prints). A second
writer of the same output waits for the first, then works on what the first wrote, so two
concurrent `dynsurf import --append` both land. The kernel drops the lock when its holder
dies, even by `kill -9`; the lock file is removed when the lock is released.

Holding the lock means no live writer of `path` exists, so temporaries that an interrupted or
killed writer left beside it (`.NAME.XXXXXXXX.tmp` from `atomic_file`/`atomic_dir`,
`.NAME.old-PID` from a replace) are stale: `writer_lock` removes them before the new write.

The lock is re-entrant within one thread (`Dataset.extend` locks, then its `atomic_dir`
locks the same path again). POSIX only (fcntl), like the rest of dynsurf's tooling."""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shutil
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

_held: dict[tuple[int, str], int] = {}  # (thread, lock file) -> depth
_guard = threading.Lock()

WaitFn = Callable[[Path, str], None]


def _file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def lock_file(path: str | Path) -> Path:
    """The lock file of output `path`: `.NAME.lock` beside it."""
    path = Path(os.path.abspath(path))
    return path.with_name(f".{path.name}.lock")


def _stale_pattern(name: str) -> re.Pattern[str]:
    # tempfile's names: prefix + 8 characters of [a-z0-9_] + suffix
    return re.compile(rf"\.{re.escape(name)}\.(?:[a-z0-9_]{{8}}\.tmp|old-\d+)")


def stale_temporaries(path: str | Path) -> list[Path]:
    """Temporaries that writers of `path` leave beside it while they work (stale whenever no
    writer holds the lock)."""
    path = Path(os.path.abspath(path))
    pat = _stale_pattern(path.name)
    try:
        names = os.listdir(path.parent)
    except OSError:
        return []
    return sorted(path.parent / n for n in names if pat.fullmatch(n))


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def _say_waiting(path: Path, holder: str) -> None:
    who = f" (pid {holder})" if holder else ""
    print(f"waiting for another dynsurf process{who} writing {path} ...", file=sys.stderr,
          flush=True)


def _say_removed(path: Path, stale: list[Path]) -> None:
    print(f"note: removed {len(stale)} stale temporar{'y' if len(stale) == 1 else 'ies'} of an "
          f"interrupted write of {path}: {', '.join(p.name for p in stale)}", file=sys.stderr,
          flush=True)


def _open_lock(lock: Path) -> tuple[int, bool]:
    """(fd, writable) of the lock file; fd -1 where no lock file can be made at all (a
    read-only or missing directory: the write itself then fails with its own error)."""
    try:
        return os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, _file_mode()), True
    except PermissionError:
        try:  # another user's lock file in a shared directory: flock works read-only too
            return os.open(lock, os.O_RDONLY | os.O_CLOEXEC), False
        except OSError:
            return -1, False
    except OSError:
        return -1, False


def _acquire(lock: Path, target: Path, on_wait: WaitFn) -> int:
    """The locked fd (-1: no lock could be taken, see `_open_lock`)."""
    while True:
        fd, writable = _open_lock(lock)
        if fd < 0:
            return fd
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
                on_wait(target, holder)
                fcntl.flock(fd, fcntl.LOCK_EX)
            # the holder before us removed the file on release: lock the one now at `lock`
            try:
                st, mine = os.stat(lock), os.fstat(fd)
                same = (st.st_dev, st.st_ino) == (mine.st_dev, mine.st_ino)
            except FileNotFoundError:
                same = False
            if same:
                if writable:
                    os.ftruncate(fd, 0)
                    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
                return fd
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)


@contextlib.contextmanager
def writer_lock(path: str | Path, *, on_wait: WaitFn | None = None,
                on_stale: Callable[[Path, list[Path]], None] | None = None) -> Iterator[None]:
    """Hold the exclusive writer lock of output `path` (waiting for a live writer, then
    removing dead writers' temporaries beside `path`). The parent directory must exist."""
    lock = lock_file(path)
    key = (threading.get_ident(), str(lock))
    with _guard:
        depth = _held.get(key, 0)
        _held[key] = depth + 1
    if depth:
        try:
            yield
        finally:
            with _guard:
                _held[key] -= 1
        return
    fd = -1
    try:
        fd = _acquire(lock, Path(path), on_wait or _say_waiting)
        stale = stale_temporaries(path) if fd >= 0 else []
        if stale:
            for p in stale:
                _remove(p)
            (on_stale or _say_removed)(Path(path), stale)
        yield
    finally:
        with _guard:
            del _held[key]
        if fd >= 0:
            with contextlib.suppress(OSError):
                os.unlink(lock)  # while still holding it: see _acquire
            os.close(fd)
