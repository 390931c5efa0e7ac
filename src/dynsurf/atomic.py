"""Atomic writes: an interrupted job leaves the previous state intact, never half a file.

Each write holds the output's writer lock (`dynsurf.locking`): concurrent writers of one
output take turns, and temporaries a killed writer left beside it are removed first."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import stat
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dynsurf.artifacts import ARTIFACTS, ArtifactSpec
from dynsurf.errors import OutputError, OutputExistsError, UnsafeOverwriteError, shorten
from dynsurf.locking import writer_lock

#: set by the CLI's Ctrl-C / SIGTERM handler. The KeyboardInterrupt it raises can be lost on
#: its way up -- raised while a `__del__` runs it is only printed, and a C library may turn it
#: into an error of its own -- so no atomic write commits after one, whatever happened to the
#: exception; code that deliberately finishes after a Ctrl-C (training keeps its best model)
#: calls `interrupt_handled` first.
_interrupted = threading.Event()


def note_interrupt() -> None:
    """A Ctrl-C or SIGTERM arrived: refuse every commit until `interrupt_handled`."""
    _interrupted.set()


def interrupt_handled() -> None:
    """The interrupt was caught on purpose and the work stops cleanly: commits may go on."""
    _interrupted.clear()


def _commit_allowed() -> None:
    if _interrupted.is_set():
        raise KeyboardInterrupt


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# mkstemp/mkdtemp create 0600/0700 entries; results get the usual umask-based modes instead
FILE_MODE = 0o666 & ~_umask()
DIR_MODE = 0o777 & ~_umask()


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


#: why an output that was checked before the work exists when the writer lock is taken
MEANWHILE = "already exists: another dynsurf process wrote it while this one worked"


def recheck_output(path: Path, overwrite: bool | None, kind: Replaceable | None) -> None:
    """Under the writer lock, just before committing: `path` may have been written by
    another process since `prepare_output` passed (two writers of one target take turns on
    the lock; the second must not silently replace the first's output). `overwrite=None`:
    the caller replaces whatever regular file is there (intermediate files)."""
    if overwrite is None or not os.path.lexists(path):
        return
    if not overwrite:
        raise OutputExistsError(MEANWHILE, path=path, replaceable=is_replaceable(path, kind))
    check_replaceable(path, kind)


def _commit_file(tmp: str, path: Path, overwrite: bool | None,
                 kind: Replaceable | None) -> None:
    """Under the writer lock: recheck `path` (`recheck_output`), then rename the finished
    temporary `tmp` onto it."""
    recheck_output(path, overwrite, kind)
    if path.is_dir() and not path.is_symlink():  # a folder written there meanwhile
        raise UnsafeOverwriteError(f"{MEANWHILE} (a directory; nothing was replaced)", path=path)
    _commit_allowed()
    with output_errors(path):
        os.replace(tmp, path)
    _fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_file(path: str | Path, mode: str = "wb", *, overwrite: bool | None = None,
                kind: Replaceable | None = None) -> Iterator[Any]:
    """Open a temporary sibling of `path` for writing; on success it replaces `path`.

    With `overwrite` False, a `path` that exists when the work is done is refused (another
    writer made it meanwhile); with True it must be replaceable as `kind` (`check_replaceable`).
    Left None (the default), any regular file there is replaced."""
    path = Path(path)
    with output_errors(path):
        if path.is_dir() and not path.is_symlink():
            raise UnsafeOverwriteError("is a directory, not a file: refused", path=path)
        path.parent.mkdir(parents=True, exist_ok=True)
    with writer_lock(path):
        with output_errors(path):
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.chmod(tmp, FILE_MODE)
        try:
            with os.fdopen(fd, mode) as fh:
                yield fh
                fh.flush()
                os.fsync(fh.fileno())
            _commit_file(tmp, path, overwrite, kind)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = "", *, overwrite: bool | None = None,
                kind: Replaceable | None = None) -> Iterator[Path]:
    """A temporary sibling of `path` (created empty with the umask's mode, not mkstemp's 0600)
    for writers that take a file name (ffmpeg, Pillow); it replaces `path` on success and is
    removed on failure. The commit takes the writer lock and rechecks `path` as `atomic_file`
    does (`overwrite`, `kind`), so two writers of one target never both succeed."""
    path = Path(path)
    with output_errors(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        # ".part": not a name `locking.stale_temporaries` takes for a dead writer's (this
        # temporary lives outside the lock until its commit takes it)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".part{suffix}",
                                   dir=path.parent)
    os.close(fd)
    os.chmod(tmp, FILE_MODE)
    try:
        yield Path(tmp)
        with writer_lock(path):
            _commit_file(tmp, path, overwrite, kind)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | Path, data: bytes, *, overwrite: bool | None = None,
                       kind: Replaceable | None = None) -> None:
    """`data` to `path` atomically (`overwrite`, `kind`: as `atomic_file`)."""
    with atomic_file(path, "wb", overwrite=overwrite, kind=kind) as fh:
        fh.write(data)


def atomic_write_json(path: str | Path, obj: Any) -> None:
    with atomic_file(path, "w") as fh:
        json.dump(obj, fh, indent=2, sort_keys=False)
        fh.write("\n")


@contextlib.contextmanager
def atomic_dir(path: str | Path, *, overwrite: bool = False,
               kind: Replaceable | None = None) -> Iterator[Path]:
    """Build a directory under a temporary name; rename it into place only on success.

    With `overwrite`, an existing directory at `path` is replaced (the old one is removed only
    after the new one is complete) if it is an output of the same `kind` (see `Replaceable`;
    without a kind only an empty directory) — anything else is refused, nothing deleted."""
    path = Path(path)
    prepare_output(path, overwrite=overwrite, kind=kind)
    with output_errors(path):
        path.parent.mkdir(parents=True, exist_ok=True)
    with writer_lock(path):
        if os.path.lexists(path) and not overwrite:  # written meanwhile by a writer we waited for
            raise OutputExistsError(MEANWHILE, path=path, replaceable=is_replaceable(path, kind))
        with output_errors(path):
            tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
        os.chmod(tmp, DIR_MODE)
        try:
            with output_errors(path, inside=tmp):
                yield tmp
            if os.path.lexists(path):
                if not overwrite:  # another writer's output appeared while we worked
                    raise OutputExistsError(MEANWHILE, path=path,
                                            replaceable=is_replaceable(path, kind))
                check_replaceable(path, kind)  # again: it may have appeared while we worked
            _commit_allowed()
            swap_into_place(tmp, path)
            _fsync_dir(path.parent)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


# ---------------------------------------------------------------------- safe replacement
@dataclass(frozen=True)
class Replaceable:
    """What an existing output may be for `overwrite` to replace it: `what` names the kind in
    messages; `owns(path)` says whether the existing `path` is one (an artifact directory
    whose manifest says so, a folder holding only files we write, or a regular file)."""

    what: str
    owns: Callable[[Path], bool]
    directory: bool = True
    manifest: str | None = None  # the manifest file an artifact directory of this kind has
    #: the first entry of an existing folder that is not one of ours (named in a refusal)
    foreign: Callable[[Path], str | None] | None = None


#: the manifests of dynsurf artifact directories (an output never goes inside one)
_ARTIFACT_MANIFESTS = tuple(a.manifest for a in ARTIFACTS.values())
#: hidden leftovers of our own interrupted writes, which an artifact directory may hold
_OUR_TEMPORARIES = re.compile(r"\..+\.(tmp|old-[0-9]+)")


def artifact_kind(what: str, manifest: str, fmt: str,
                  entries: tuple[str, ...] = ()) -> Replaceable:
    """A dynsurf artifact directory: replaceable when `manifest` in it has `"format": fmt`
    and (given `entries`) it holds nothing but those names and our own temporaries, so a
    folder that merely has a copy of a manifest among other files is not taken for one."""
    allowed = {manifest, *entries}

    def foreign(path: Path) -> str | None:
        if not entries:
            return None
        try:
            names = sorted(e.name for e in os.scandir(path))
        except OSError:
            return None
        return next((n for n in names if n not in allowed
                     and not _OUR_TEMPORARIES.fullmatch(n)), None)

    def owns(path: Path) -> bool:
        m = path / manifest
        try:
            if m.is_symlink() or not m.is_file() or m.stat().st_size > (64 << 20):
                return False
            d = json.loads(m.read_bytes().decode("utf-8"))
            os.scandir(path).close()
        except (OSError, ValueError, RecursionError):
            return False
        if foreign(path) is not None:
            return False
        return isinstance(d, dict) and d.get("format") == fmt

    return Replaceable(what, owns, manifest=manifest, foreign=foreign)


def replaceable(spec: ArtifactSpec, *, with_payload: bool = True) -> Replaceable:
    """What `--overwrite` may replace for the artifact kind `spec` (dynsurf.artifacts): a
    directory whose manifest has the kind's format and (`with_payload`) that holds nothing
    but the kind's payload entries. Without `with_payload` any such directory (the kind
    replacing itself, whatever else it carries)."""
    return artifact_kind(spec.what, spec.manifest, spec.format,
                         spec.payload if with_payload else ())


def folder_kind(what: str, files: str, subfolders: str | None = None) -> Replaceable:
    """A plain output folder: replaceable when every entry is a regular file whose name
    matches `files` (a regex), or a folder matching `subfolders` that holds only such files."""
    file_re = re.compile(files)
    sub_re = re.compile(subfolders) if subfolders else None

    def first_foreign(path: Path, depth: int) -> str | None:
        """The first entry (relative to the folder) that is not ours; "" if unreadable."""
        try:
            entries = sorted(os.scandir(path), key=lambda e: e.name)
        except OSError:
            return ""
        for e in entries:
            if e.is_symlink():
                return e.name
            if e.is_file():
                if not file_re.fullmatch(e.name):
                    return e.name
            elif e.is_dir():
                if depth or sub_re is None or not sub_re.fullmatch(e.name):
                    return e.name
                inner = first_foreign(Path(e.path), depth + 1)
                if inner is not None:
                    return f"{e.name}/{inner}" if inner else e.name
            else:
                return e.name
        return None

    return Replaceable(what, lambda p: first_foreign(p, 0) is None,
                       foreign=lambda p: first_foreign(p, 0) or None)


def file_kind(what: str = "file") -> Replaceable:
    """A single output file: replaceable when the existing path is a regular file."""
    return Replaceable(what, lambda p: p.is_file() and not p.is_symlink(), directory=False)


def _describe_existing(path: Path, kind: Replaceable | None) -> str:
    if path.is_symlink():
        return "a symbolic link"
    if path.is_dir():
        for manifest in _ARTIFACT_MANIFESTS:
            if (path / manifest).is_file():
                if kind is not None and manifest == kind.manifest:
                    return f"a directory with {manifest} but also other files"
                return f"a directory with {manifest} of another kind"
        odd = kind.foreign(path) if kind is not None and kind.foreign is not None else None
        if odd:  # the entry that makes it not ours, not merely the first one
            return f"a directory holding other files (such as {shorten(odd)})"
        try:
            names = sorted(e.name for e in os.scandir(path))
        except OSError:
            names = []
        example = (f" ({shorten(names[0])}{', ...' if len(names) > 1 else ''})" if names
                   else "")
        return f"a directory holding other files{example}"
    if path.is_file():
        return "a regular file"
    return "not a regular file or directory"


def check_replaceable(path: str | Path, kind: Replaceable | None) -> None:
    """Refuse (UnsafeOverwriteError, naming `path` and what it is) to replace an existing
    `path` that is not an output of `kind`; an empty directory may always be replaced by a
    directory output. Nothing is deleted here."""
    path = Path(path)
    if not os.path.lexists(path):
        return
    is_dir = path.is_dir() and not path.is_symlink()
    if (kind is None or kind.directory) and is_dir:
        with contextlib.suppress(OSError):
            if not any(os.scandir(path)):
                return
    if kind is not None and not path.is_symlink() and kind.owns(path):
        return
    what = kind.what if kind is not None else "empty directory"
    article = "an" if what[:1] in "aeiou" else "a"
    raise UnsafeOverwriteError(
        f"refusing to replace it: it is {_describe_existing(path, kind)}, not {article} {what}"
        + (" or an empty directory" if kind is None or kind.directory else "")
        + "; nothing was deleted (remove it yourself or choose another output)", path=path)


def prepare_output(path: str | Path, *, overwrite: bool,
                   kind: Replaceable | None = None) -> None:
    """The one check before writing an output: an existing `path` is an OutputExistsError
    unless `overwrite`, and with `overwrite` it must be replaceable (`check_replaceable`)."""
    path = Path(path)
    check_parent(path)
    if not os.path.lexists(path):
        return
    if not overwrite:
        raise OutputExistsError("already exists", path=path,
                                replaceable=is_replaceable(path, kind))
    check_replaceable(path, kind)


def is_replaceable(path: Path, kind: Replaceable | None) -> bool:
    """Whether `--overwrite` would replace the existing `path` (so a hint may say so)."""
    try:
        check_replaceable(path, kind)
    except UnsafeOverwriteError:
        return False
    return True




def enclosing_artifact(path: str | Path) -> Path | None:
    """The dynsurf artifact directory (dataset, model, graph, character, rig) that `path` would
    be written inside, following symbolic links of its folders; None when there is none. A
    folder is one when its manifest is a small JSON object whose format is "dynsurf.*"."""
    try:
        parent = Path(os.path.realpath(Path(path).absolute().parent))
    except (OSError, ValueError):
        return None
    for folder in (parent, *parent.parents):
        for name in _ARTIFACT_MANIFESTS:
            m = folder / name
            try:
                if not m.is_file() or m.stat().st_size > (64 << 20):
                    continue
                d = json.loads(m.read_bytes().decode("utf-8"))
            except (OSError, ValueError, RecursionError):
                continue
            if isinstance(d, dict) and str(d.get("format", "")).startswith("dynsurf."):
                return folder
    return None


def check_parent(path: str | Path) -> None:
    """Fail early (OutputError naming `path`) when `path` cannot be created: an existing
    ancestor is a regular file, or the nearest existing one is not a writable directory, or
    it lies inside a dynsurf artifact directory (writing there would alter that artifact)."""
    path = Path(path)
    inside = enclosing_artifact(path)
    if inside is not None:
        raise OutputError(f"cannot be written inside the dynsurf artifact {inside} (it would "
                          "alter it): choose a path outside it", path=path)
    for parent in path.absolute().parents:
        if os.path.lexists(parent):
            if not parent.is_dir():
                raise OutputError("cannot be written: a parent of it is a regular file, not a "
                                  f"directory ({parent})", path=path)
            if not os.access(parent, os.W_OK | os.X_OK):
                raise OutputError(f"cannot be written: permission denied ({parent})", path=path)
            return


def _force_remove(path: Path) -> None:
    """Remove a file or a whole tree, making read-only directories writable on the way."""

    def retry(func: Callable[..., Any], p: str, _exc: object) -> None:
        parent = os.path.dirname(p)
        with contextlib.suppress(OSError):
            os.chmod(parent, os.stat(parent).st_mode | stat.S_IRWXU)
        if os.path.isdir(p) and not os.path.islink(p):
            with contextlib.suppress(OSError):
                os.chmod(p, os.stat(p).st_mode | stat.S_IRWXU)
        func(p)

    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, onerror=retry)  # onexc is 3.12+
    else:
        path.unlink()


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EXDEV):
        return False  # file system or kernel without it: the two-rename fallback
    raise OSError(err, os.strerror(err), str(b))


def swap_into_place(tmp: Path, path: Path) -> None:
    """Rename the finished `tmp` to `path`. An existing `path` is swapped with `tmp` in one
    atomic step where the system can (so `path` is never missing, even if the process is
    killed), else moved aside first and put back if the second rename fails; the previous
    version is then removed. No `.NAME.old-PID` stays behind: if the old one cannot be removed
    the error names it."""
    if not os.path.lexists(path):
        with output_errors(path):
            os.replace(tmp, path)
        return
    with output_errors(path):
        swapped = _exchange(tmp, path)
    if swapped:  # tmp now holds the previous version
        try:
            _force_remove(tmp)
        except OSError as e:
            raise OutputError(f"written, but the version it replaced could not be removed "
                              f"from {tmp} ({e.strerror or e})", path=path) from e
        return
    old = path.with_name(f".{path.name}.old-{os.getpid()}")
    with output_errors(path):
        os.replace(path, old)
    try:
        with output_errors(path):
            os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.replace(old, path)  # the previous version back where it was
        raise
    try:
        _force_remove(old)
    except OSError as e:
        raise OutputError(f"written, but the version it replaced could not be removed from "
                          f"{old} ({e.strerror or e})", path=path) from e


_WHY = {
    errno.ENOTDIR: "a parent of it is a regular file, not a directory",
    errno.EEXIST: "a parent of it is a regular file, not a directory",
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.EROFS: "read-only file system",
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EISDIR: "it is a directory",
    errno.ENAMETOOLONG: "file name too long",
}
_OUTPUT_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS)


@contextlib.contextmanager
def output_errors(path: str | Path, *, inside: Path | None = None) -> Iterator[None]:
    """Turn an OSError about the output `path` into one OutputError naming it (why it cannot
    be written: parent is a file, permission, read-only, no space). With `inside`, only errors
    on files under `inside` (our temporary build directory) or a full / read-only disk count;
    other OSErrors (reading an input) pass through."""
    try:
        yield
    except OutputError:
        raise
    except OSError as e:
        if inside is not None:
            fn = str(e.filename or "")
            if not (fn.startswith(str(inside)) or e.errno in _OUTPUT_ERRNOS):
                raise
        why = _WHY.get(e.errno or 0, e.strerror or str(e))
        if e.errno == errno.EEXIST and Path(path).exists():
            why = "already exists" if Path(path).is_dir() else "exists and is not a directory"
        raise OutputError(f"cannot be written: {why}", path=path) from e
