"""A point cache and its template mesh (`walk.pc2` + `walk.pc2.obj`) replaced as a pair.

Two fixed names cannot be renamed into place at once, and neither file names the other (as
a .gltf names its buffer), so the pair is committed through a journal, as a database does:

1. both files are written under hidden staged names beside their targets
   (`.walk.pc2.pair-PID.pc2`, `.walk.pc2.pair-PID.obj`), and flushed to disk;
2. the journal `.walk.pc2.pair` (JSON: staged name -> target name) is written atomically:
   this is the commit, from here on the new pair is the one on disk;
3. the staged files are renamed onto their targets, then the journal is removed.

An interruption before 2 leaves the old pair (and staged files, removed by the next write);
after 2, the next dynsurf write of the cache, or a dynsurf read of the pair, finishes the
renames first (`finish_pair`), so the pair is then the new one. Everything runs under the
folder's writer lock (`dynsurf.locking`): whoever holds it knows the journal's writer is
gone. A journal is trusted only so far: it may name nothing but this cache's staged files
and targets, in the same folder, as regular files (never links)."""

from __future__ import annotations

import contextlib
import json
import os
import re
from collections.abc import Callable
from pathlib import Path

from dynsurf.atomic import atomic_write_bytes
from dynsurf.errors import InputError
from dynsurf.locking import writer_lock

#: the largest journal read (ours are a few hundred bytes)
_MAX_JOURNAL = 64 << 10


def journal_path(cache: Path) -> Path:
    """The journal of the pair whose cache is `cache`: `.walk.pc2.pair` beside it."""
    return cache.with_name(f".{cache.name}.pair")


def _staged_pattern(cache: Path) -> re.Pattern[str]:
    suffixes = "|".join(re.escape(s) for s in {cache.suffix, ".obj"} if s)
    return re.compile(rf"\.{re.escape(cache.name)}\.pair-\d+(?:{suffixes})")


def _staged(cache: Path, target: Path) -> Path:
    """The hidden name `target` is written under (its own suffix: writers go by it)."""
    return cache.with_name(f".{cache.name}.pair-{os.getpid()}{target.suffix}")


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _read_journal(cache: Path) -> dict[str, str] | None:
    """The journal's staged name -> target name, None when there is none; an InputError
    when it is not one this writer made for `cache`."""
    j = journal_path(cache)
    if not os.path.lexists(j):
        return None
    try:
        if j.is_symlink() or not j.is_file() or j.stat().st_size > _MAX_JOURNAL:
            raise InputError("not a dynsurf pair journal (a link, not a file, or too big); "
                             "nothing was changed", path=j)
        doc = json.loads(j.read_bytes())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        raise InputError(f"unreadable pair journal ({e}); nothing was changed", path=j) from None
    staged, targets = _staged_pattern(cache), {cache.name, cache.name + ".obj"}
    if (not isinstance(doc, dict) or not doc
            or not all(isinstance(k, str) and isinstance(v, str) for k, v in doc.items())
            or not all(staged.fullmatch(k) for k in doc)
            or not set(doc.values()) <= targets):
        raise InputError("not a dynsurf pair journal for this cache; nothing was changed",
                         path=j)
    return dict(doc)


def _roll_forward(cache: Path) -> bool:
    """Finish an interrupted commit (the writer lock held); True when there was one."""
    todo = _read_journal(cache)
    if todo is None:
        return False
    folder = cache.parent
    for name, target in todo.items():
        src = folder / name
        if src.is_symlink():
            raise InputError("a staged file of an interrupted pair is a link; nothing was "
                             "changed", path=src)
        if src.is_file():
            os.replace(src, folder / target)
    _fsync_dir(folder)
    journal_path(cache).unlink()
    _fsync_dir(folder)
    return True


def _remove_staged(cache: Path) -> None:
    """Staged files no journal names (an interrupted write's, from before its commit), and
    the temporaries an atomic write of one left (`.<staged>.XXXXXXXX.tmp`)."""
    staged = _staged_pattern(cache).pattern
    pat = re.compile(rf"(?:{staged})|\.(?:{staged})\.[a-z0-9_]{{8}}\.tmp")
    with contextlib.suppress(OSError):
        for n in os.listdir(cache.parent):
            p = cache.parent / n
            if pat.fullmatch(n) and not p.is_symlink() and p.is_file():
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()


def finish_pair(cache: str | Path) -> bool:
    """Before a read of `cache` and its template: finish a commit an interrupted writer
    left (True when there was one), so the pair read is the new one, never a mix. A cache
    with no journal beside it costs one `stat`."""
    cache = Path(os.path.abspath(cache))
    if not os.path.lexists(journal_path(cache)):
        return False
    try:
        with writer_lock(cache):
            return _roll_forward(cache)
    except OSError as e:
        raise InputError(f"an interrupted export left this cache and its template half "
                         f"replaced, and finishing it failed ({e.strerror or e}): export "
                         "it again", path=cache) from None


def write_pair(cache: Path, template: Path, write_cache: Callable[[Path], None],
               write_template: Callable[[Path], None],
               recheck: Callable[[], None]) -> None:
    """Write `cache` and its `template` (`write_cache(path)`, `write_template(path)` write
    the bytes) as a pair that after any interruption is the old one or the new one. Under
    the folder's writer lock: first a pair an interrupted writer left is finished and its
    staged files removed, then `recheck()` (the targets' overwrite rule, again: another
    writer may have finished first)."""
    cache = Path(os.path.abspath(cache))
    template = Path(os.path.abspath(template))
    if template.parent != cache.parent or template.name != cache.name + ".obj":
        raise ValueError(f"{template}: the template must be {cache.name}.obj beside {cache}")
    with writer_lock(cache):
        _roll_forward(cache)
        _remove_staged(cache)
        recheck()
        staged = {_staged(cache, cache): cache, _staged(cache, template): template}
        try:
            for s, write in zip(staged, (write_cache, write_template), strict=True):
                write(s)
                with open(s, "rb") as fh:
                    os.fsync(fh.fileno())
            journal = json.dumps({s.name: t.name for s, t in staged.items()}).encode()
            atomic_write_bytes(journal_path(cache), journal)  # the commit
        except BaseException:
            for s in staged:
                with contextlib.suppress(FileNotFoundError):
                    s.unlink()
            raise
        _roll_forward(cache)
