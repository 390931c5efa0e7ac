"""The tiled graph build's work directory, in one place: which folder a build works in
(`work_directory`: `--work-dir`, beside the output for a scheduler's workers, or the system's
temporary folder), the build's own area inside it (`work_area`, named by `fingerprint`: kept
on failure so that a rerun resumes, removed -- our files only -- on success). What the area
holds is trusted only as `graph.tiled.TaskStore` checks it."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import asdict
from pathlib import Path

from dynsurf.atomic import check_parent, output_errors
from dynsurf.errors import OutputError
from dynsurf.graph.params import GraphParams
from dynsurf.graph.similarity import Kernel
from dynsurf.graph.source import GraphInput
from dynsurf.graph.tiled import TaskStore

__all__ = ["default_work_dir", "fingerprint", "work_area", "work_directory"]


def default_work_dir(output: Path) -> Path:
    """Where a build on a running scheduler keeps its work files without `--work-dir`: a
    hidden folder beside the output (`.GRAPH.work`), on the filesystem that the workers must
    share with this machine anyway to read the dataset and write beside the graph."""
    return output.parent / f".{output.name}.work"


@contextmanager
def work_directory(work_dir: Path | None, output: Path, *, remote: bool) -> Iterator[Path | None]:
    """The folder the tiled build makes its own work folder in (and removes): `--work-dir`,
    else `default_work_dir` for a scheduler's workers, else None (local workers and this
    process share the system's temporary directory). A folder made here is removed
    afterwards if it is empty (never anything inside it that is not ours)."""
    if work_dir is None and not remote:
        yield None
        return
    path = default_work_dir(output) if work_dir is None else work_dir
    if Path(os.path.realpath(path)).is_relative_to(os.path.realpath(output)):
        raise OutputError("the work directory cannot be inside the graph it builds: choose a "
                          "path outside it", path=path)
    made = False
    if os.path.lexists(path):
        if not path.is_dir():
            raise OutputError("--work-dir must be a directory", path=path)
    else:
        check_parent(path)
        if not path.parent.is_dir():
            raise OutputError("the work directory's parent folder does not exist", path=path)
        path.mkdir()
        made = True
    try:
        yield path
    finally:
        if made:
            with suppress(OSError):  # not empty: another build's files, left alone
                path.rmdir()


@contextmanager
def work_area(work_dir: str | Path | None, tiled: bool,
              key: str) -> Iterator[tuple[Path, TaskStore] | None]:
    """Where a tiled build keeps its files: None for the in-memory build. Without
    `work_dir`, a fresh temporary directory, removed on the way out whatever happens (no
    resume). With one, `work_dir/dynsurf-graph-<key>` (`key`: the `fingerprint` of input,
    parameters and kernel), where finished tasks are stored: kept when the build fails or
    is interrupted, so that a rerun resumes, and removed -- our files only -- when it
    succeeds. The folder must be a real folder of this user's (OutputError otherwise: it is
    never followed elsewhere); what it holds is trusted only as `TaskStore` checks it."""
    if not tiled:
        yield None
        return
    if work_dir is None:
        with output_errors(Path(tempfile.gettempdir())):
            area = Path(tempfile.mkdtemp(prefix="dynsurf-graph-"))
        try:
            yield area, TaskStore(None)
        finally:
            shutil.rmtree(area, ignore_errors=True)
        return
    area = Path(work_dir) / f"dynsurf-graph-{key}"
    with output_errors(area):
        area.mkdir(parents=True, exist_ok=True)
    st = os.lstat(area)
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
        raise OutputError("is not a work folder of this user's (a symbolic link or another "
                          "user's folder): nothing in it was read or removed; remove it or "
                          "choose another --work-dir", path=area)
    store = TaskStore(area)
    yield area, store
    store.remove_own()  # what this build wrote or proved its own: nothing else
    with contextlib.suppress(OSError):  # something not ours is there: leave it
        area.rmdir()


def fingerprint(source: GraphInput, params: GraphParams, kernel: Kernel | None,
                 tile: int) -> str:
    """16 hex digits naming a tiled build's work area: everything its task results depend
    on (the input's content, the parameters, the kernel, the tile)."""
    key = {"version": 1, "kind": source.kind, "content": source.content_hash,
           "frames": source.frames, "params": asdict(params), "tile": tile,
           "kernel": None if kernel is None else [kernel.compiled, kernel.block, kernel.K]}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
