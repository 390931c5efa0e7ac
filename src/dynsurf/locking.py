"""One writer at a time per output, and the leftovers of dead writers cleaned on the next write.

Every write through `dynsurf.atomic` (and every read-modify-write such as
`Dataset.extend`) holds `writer_lock(path)`: an exclusive `fcntl.flock` on the directory that
holds `path` (outputs are replaced by renaming a sibling into place, so the directory is what
stays put). A second writer in the same place waits for the first, then works on what the
first wrote, so two concurrent `dynsurf import --append` both land. No lock file is made:
nothing is left behind, and the kernel drops the lock when its holder dies, even by `kill -9`.
Writers of different outputs in one directory take turns too (the lock is per directory).

Holding the lock means no live dynsurf writer works in that directory, so temporaries that an
interrupted or killed writer left beside `path` (`.NAME.XXXXXXXX.tmp` from
`atomic_file`/`atomic_dir`, `.NAME.old-PID` from a replace) are stale: `writer_lock` removes
them before the new write and says so.

Processes forked while the lock is held (a reader pool) share it until they exit; dynsurf's
pools end inside the write that started them. The lock is re-entrant within one thread
(`Dataset.extend` locks, then its `atomic_dir` locks the same directory again). POSIX only
(fcntl), like the rest of dynsurf's tooling."""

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

_held: dict[tuple[int, int, int], int] = {}  # (thread, st_dev, st_ino) of the directory -> depth
_guard = threading.Lock()

WaitFn = Callable[[Path], None]
StaleFn = Callable[[Path, list[Path]], None]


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


def _say_waiting(path: Path) -> None:
    print(f"waiting for another dynsurf process writing in {path.parent} (for {path.name}) ...",
          file=sys.stderr, flush=True)


def _say_removed(path: Path, stale: list[Path]) -> None:
    print(f"note: removed {len(stale)} stale temporar{'y' if len(stale) == 1 else 'ies'} of an "
          f"interrupted write of {path}: {', '.join(p.name for p in stale)}", file=sys.stderr,
          flush=True)


@contextlib.contextmanager
def writer_lock(path: str | Path, *, on_wait: WaitFn | None = None,
                on_stale: StaleFn | None = None) -> Iterator[None]:
    """Hold the writer lock of the directory that holds output `path` (waiting for a live
    writer there, then removing dead writers' temporaries beside `path`). Where the directory
    cannot be opened (missing), no lock is taken: the write itself then fails with its own
    error."""
    path = Path(os.path.abspath(path))
    try:
        fd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except OSError:
        yield
        return
    try:
        st = os.fstat(fd)
        key = (threading.get_ident(), st.st_dev, st.st_ino)
        with _guard:
            depth = _held.get(key, 0)
            _held[key] = depth + 1
        try:
            if not depth:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    (on_wait or _say_waiting)(path)
                    fcntl.flock(fd, fcntl.LOCK_EX)
            stale = stale_temporaries(path)
            if stale:
                for p in stale:
                    _remove(p)
                (on_stale or _say_removed)(path, stale)
            yield
        finally:
            with _guard:
                _held[key] -= 1
                if not _held[key]:
                    del _held[key]
    finally:
        os.close(fd)  # closing the last descriptor of the directory releases the lock
