"""Import capture files into a Dataset: read, validate, centre, store — all or nothing.

Inputs are processed one at a time (memory bounded by the largest motion) into a temporary
dataset directory that replaces the target only when every input has passed: a refused input
leaves no dataset behind, and with `append` the previous dataset stays byte-identical."""

from __future__ import annotations

import unicodedata
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dynsurf.atomic import check_parent, prepare_output
from dynsurf.cluster import usable_cores
from dynsurf.data.centre import centre_inplace
from dynsurf.data.dataset import KIND as DATASET_KIND
from dynsurf.data.dataset import Dataset, check_motion_name
from dynsurf.data.formats import (
    input_format,
    probe_frames,
    read_raw,
    template_suffixes,
)
from dynsurf.data.formats.base import (
    Progress,
    RawSequence,
    no_progress,
    os_errors_as_input_errors,
)
from dynsurf.data.validate import check_errors, check_same_topology, check_warnings
from dynsurf.errors import InputError
from dynsurf.values import CAPTURE_FPS, check_units, check_up_axis

DEFAULT_FPS = 30.0
MAX_FRAME_NAME_CHARS = 1_000_000  # all frame names are kept (npz export) up to this total


@dataclass
class ImportResult:
    path: Path
    motions: list[tuple[str, int]]  # (name, frames) imported by this call
    warnings: list[str] = field(default_factory=list)


def parse_root_vertices(spec: str | Path | None) -> np.ndarray | None:
    """`--root-vertices`: a file of indices (whitespace/comma separated, or .npy) or "i,j,k".
    -> indices `(k,)` int64."""
    if spec is None or str(spec) == "":
        return None
    p = Path(spec)
    try:
        if p.is_file():
            if p.suffix == ".npy":
                idx = np.load(p).reshape(-1)
            else:
                idx = np.array(p.read_text().replace(",", " ").split(), dtype=np.int64)
        else:
            idx = np.array([s for s in str(spec).replace(" ", "").split(",") if s],
                           dtype=np.int64)
    except (ValueError, OSError) as e:
        raise InputError(f"root vertices {spec!r}: not a list of vertex indices ({e})") from None
    if idx.size == 0:
        raise InputError(f"root vertices {spec!r}: empty vertex set")
    return idx.astype(np.int64)


def default_name(path: Path) -> str:
    """Motion name from an input path: its stem, made a valid name (`check_motion_name`:
    ASCII letters and digits, `_-.`, at most 200 characters): accents are dropped (`wälk` ->
    `walk`), any other character becomes `_`; nothing usable left gives `motion`."""
    stem = path.name if path.is_dir() else path.stem
    plain = "".join(c for c in unicodedata.normalize("NFKD", stem)
                    if not unicodedata.combining(c))
    clean = "".join(c if (c.isascii() and c.isalnum()) or c in "_-." else "_"
                    for c in plain).lstrip("._-")
    return clean[:200] if clean.strip("_") else "motion"


def _centre(raw: RawSequence, name: str, centred: bool, root_vertices: np.ndarray | None
            ) -> tuple[np.ndarray, np.ndarray, str]:
    if not centred:
        return raw.vertices, np.zeros((len(raw.vertices), 3), np.float32), "none"
    n = raw.vertices.shape[1]
    if root_vertices is not None:
        bad = root_vertices[(root_vertices < 0) | (root_vertices >= n)]
        if len(bad):
            raise InputError(
                f"root vertex index {int(bad[0])} out of range: motion {name!r} has {n} "
                f"vertices (valid: 0..{n - 1})", path=raw.source)
    v = np.ascontiguousarray(raw.vertices, dtype=np.float32)
    if not v.flags.writeable:
        v = v.copy()
    root = centre_inplace(v, root_vertices)  # the raw array is ours: no second copy
    return v, root, "centroid" if root_vertices is None else "vertices"


def check_reader_workers(workers: int | None) -> None:
    """The import's reader processes: at least 1, and no more than the machine can run (more
    reader processes than cores only wait); None: the reader's own choice."""
    if workers is None:
        return
    if workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    most = max(2, usable_cores())
    if workers > most:
        raise InputError(f"--workers {workers}: this machine has {usable_cores()} "
                         f"core(s); give --workers {most} or fewer")


@os_errors_as_input_errors
def import_motions(
    inputs: Sequence[str | Path],
    out: str | Path,
    *,
    names: Sequence[str] | None = None,
    fps: float | None = None,
    template: str | Path | None = None,
    append: bool = False,
    units: str | None = None,
    up_axis: str | None = None,
    centre: bool = True,
    root_vertices: np.ndarray | None = None,
    overwrite: bool = False,
    workers: int | None = None,
    progress: Progress = no_progress,
    on_total: Callable[[int], None] | None = None,
    warn: Callable[[str], None] | None = None,
) -> ImportResult:
    """Import each input as one motion of the dataset at `out` (see module docstring).
    Each motion is stored as vertices `(T, N, 3)` float32 and root `(T, 3)`."""
    out = Path(out)
    paths = [Path(p) for p in inputs]
    if not paths:
        raise InputError("no input given")
    if names and len(names) != len(paths):
        raise InputError(f"{len(names)} motion names given for {len(paths)} inputs: "
                         "give one per input")
    seq_names = [check_motion_name(n) for n in (names or [default_name(p) for p in paths])]
    dup = {n for n in seq_names if seq_names.count(n) > 1}
    if dup:
        raise InputError(f"two inputs would both be motion {sorted(dup)[0]!r}: name them")
    if append and overwrite:
        raise InputError("appending to a dataset and replacing it exclude each other")
    check_reader_workers(workers)
    # the values given enter here, before any input is read (a file's own: check_errors)
    if up_axis is not None:
        check_up_axis(up_axis)
    if fps is not None:
        fps = CAPTURE_FPS.check(fps, "fps")
    if units is not None:
        check_units(units)
    if template is not None and not Path(template).is_file():
        raise InputError("template mesh not found", path=template)
    formats = [input_format(p) for p in paths]  # unknown or missing inputs fail first
    if template is not None and not any(f.needs_template for f in formats):
        caches = ", ".join(template_suffixes())
        raise InputError(f"a template mesh gives the faces of point caches ({caches}), and "
                         "no input is one: it would be ignored", path=template)
    check_parent(out)
    if append:
        if not (out / "dataset.json").is_file():
            raise InputError(f"no dataset at {out} to append to")
    else:
        prepare_output(out, overwrite=overwrite, kind=DATASET_KIND)
    if on_total is not None:
        on_total(sum(probe_frames(p) for p in paths))

    result = ImportResult(out, [])
    say = warn or (lambda _m: None)

    def read(i: int) -> RawSequence:
        raw = read_raw(paths[i], template, progress, workers=workers)
        check_errors(raw)
        for note in raw.notes:
            say(f"{seq_names[i]}: {note}")
        return raw

    def store(ds: Dataset, i: int, raw: RawSequence) -> None:
        warnings = check_warnings(raw)  # on the captured positions, before centring
        v, root, mode = _centre(raw, seq_names[i], centre, root_vertices)
        names = raw.frame_names
        if sum(len(n) for n in names) > MAX_FRAME_NAME_CHARS:
            names = names[:1] + names[-1:]  # absurd names: keep dataset.json small
        extra: dict[str, object] = {"frame_names": names}
        if mode == "vertices":
            extra["root_vertices"] = root_vertices.tolist()  # type: ignore[union-attr]
        if raw.fps is not None and abs(raw.fps - ds.fps) > 1e-6:
            w = f"{seq_names[i]}: file says {raw.fps:g} fps, dataset is {ds.fps:g} fps"
            ds.meta.warnings.append(w)
            result.warnings.append(w)
            say(w)
        for w in warnings:
            w = f"{seq_names[i]}: {w}"
            ds.meta.warnings.append(w)
            result.warnings.append(w)
            say(w)
        ds.append_motion(seq_names[i], v, root, source=str(raw.source), centred=centre,
                           root_mode=mode, extra=extra)
        result.motions.append((seq_names[i], len(v)))

    def refuse_clash(ds: Dataset) -> None:
        clash = [n for n in seq_names if n in ds.motion_names]
        if clash:
            raise InputError(f"dataset {out} already has a motion named {clash[0]!r}: "
                             "pick another name")

    if append:
        existing = Dataset.open(out)
        refuse_clash(existing)
        _check_same(existing, fps, units, up_axis, out)
        with Dataset.extend(out) as ds:
            refuse_clash(ds)  # again under the lock: a concurrent append may have added it
            for i in range(len(paths)):
                raw = read(i)
                check_same_topology(raw, ds.faces, ds.num_vertices, f"dataset {out}")
                store(ds, i, raw)
                del raw
        return result

    first = read(0)
    with Dataset.build(
        out,
        first.faces,
        first.vertices.shape[1],
        name=out.name,
        fps=fps or first.fps or DEFAULT_FPS,
        units=units or first.units or "m",
        up_axis=up_axis or first.up_axis or "y",
        overwrite=overwrite,
    ) as ds:
        store(ds, 0, first)
        del first
        for i in range(1, len(paths)):
            raw = read(i)
            check_same_topology(raw, ds.faces, ds.num_vertices,
                                f"the first input ({paths[0]})")
            store(ds, i, raw)
            del raw
    return result


def _check_same(ds: Dataset, fps: float | None, units: str | None, up_axis: str | None,
                out: Path) -> None:
    """On append, the dataset's own fps/units/up axis rule; a conflicting flag is an error."""
    for flag, given, have in (("fps", fps, ds.fps), ("units", units, ds.meta.units),
                              ("up axis", up_axis, ds.meta.up_axis)):
        if given is not None and given != have:
            raise InputError(f"{flag} {given} conflicts with dataset {out} ({have}); "
                             "a dataset has one value for all its motions")
