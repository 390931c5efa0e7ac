"""Checks on an input motion before anything is written.

Errors (raise `InputError`, naming the file and frame): a recorded frame rate that is not a
positive number, fewer than 2 frames, no faces, face indices out of range, NaN/Inf
coordinates, and (`check_same_topology`) connectivity that differs from the dataset's.
Warnings (returned as strings, stored in dataset.json): degenerate faces, unreferenced
vertices, and frames whose motion is far beyond the motion's own.

Motion check. Per transition t-1 -> t, the frame's motion `d_t` is the 99th percentile of the
per-vertex displacement for spikes (sensitive to a partly scrambled frame) and the mean
displacement for jumps (whole-body motion: a local capture artefact is not a dropped frame).
With `m` the median of `d` over the motion:

* spike at frame t (vertex-order scramble, corrupt frame): `min(d_t, d_t+1) > K_SPIKE x
  max(D_t, 0.1 m)` and `> K_MED x m`, where `D_t` is the same statistic from t-1 straight to
  t+1. Smooth motion has `min(d_t, d_t+1) <= ~D_t` (measured <= 0.62 on the three real
  captures); a scrambled frame jumps away and back (measured 4-300).
* jump at t (dropped frames, a cut): `d_t > K_JUMP x max(d_t-1, d_t+1, 0.1 m)` and
  `> K_MED x m`. Real captures accelerate smoothly (ratio <= 1.2 measured); 5-10 dropped
  frames of fast motion give 2.7-14.
"""

from __future__ import annotations

import numpy as np

from dynsurf.data.formats.base import RawSequence
from dynsurf.errors import InputError, TopologyMismatchError
from dynsurf.values import CAPTURE_FPS

K_SPIKE = 3.0
K_JUMP = 2.5
K_MED = 3.0
QUANTILE = 99.0
_BLOCK = 128
MAX_SAMPLE = 4096


def _frame_label(raw: RawSequence, t: int) -> str:
    if raw.frame_files is not None:
        return f"frame {t} ({raw.frame_files[t].name})"
    return f"frame {t}"


def check_errors(raw: RawSequence) -> None:
    """Refuse a motion that cannot be imported; the message names file and frame."""
    v, f = raw.vertices, raw.faces
    ref_file = raw.frame_files[0] if raw.frame_files else raw.source
    if raw.fps is not None:  # the file's own rate enters here (an option's: the importer)
        CAPTURE_FPS.check(raw.fps, "the frame rate the file records", path=raw.source)
    if v.ndim != 3 or v.shape[2] != 3 or v.shape[1] == 0:
        raise InputError(f"no vertices (array shape {v.shape})", path=raw.source)
    if len(v) < 2:
        hint = ""
        if raw.source.is_file() and raw.source.suffix.lower() in (".obj", ".ply"):
            hint = " (for per-frame meshes, pass the folder that holds them as one input)"
        raise InputError(
            f"has {len(v)} frame{'' if len(v) == 1 else 's'}; a motion needs at least 2 "
            f"frames{hint}", path=raw.source)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InputError(f"no triangle faces (faces shape {f.shape})", path=ref_file)
    n = v.shape[1]
    bad = (f < 0) | (f >= n)
    if bad.any():
        i = int(np.flatnonzero(bad.any(axis=1))[0])
        raise InputError(
            f"face {i} references vertex {int(f[i][bad[i]][0])} (0-based), but the mesh has "
            f"{n} vertices (valid: 0..{n - 1})", path=ref_file)
    for a in range(0, len(v), _BLOCK):
        finite = np.isfinite(v[a : a + _BLOCK]).all(axis=2)
        if not finite.all():
            t, i = (int(x[0]) for x in np.nonzero(~finite))
            where, frame = raw.where(a + t)
            raise InputError(f"vertex {i} has a NaN/Inf coordinate", path=where, frame=frame)


def check_same_topology(raw: RawSequence, faces: np.ndarray, num_vertices: int,
                        reference: str) -> None:
    """Refuse a motion whose mesh is not the reference one: `faces` `(F, 3)` and
    `num_vertices` (`reference` names it)."""
    ref_file = raw.frame_files[0] if raw.frame_files else raw.source
    if raw.vertices.shape[1] != num_vertices:
        raise TopologyMismatchError(
            f"has {raw.vertices.shape[1]} vertices, {reference} has {num_vertices}: all "
            "motions of a dataset must be the same mesh", path=ref_file)
    if not np.array_equal(np.asarray(raw.faces, np.int64), np.asarray(faces, np.int64)):
        detail = (f"{len(raw.faces)} triangles vs {len(faces)}" if raw.faces.shape != faces.shape
                  else f"first differing triangle #"
                  f"{int(np.flatnonzero((raw.faces != faces).any(axis=1))[0])}")
        raise TopologyMismatchError(
            f"face connectivity differs from {reference} ({detail}): all motions of a "
            "dataset must be the same mesh", path=ref_file)


def _motion(a: np.ndarray, b: np.ndarray, quantile: float | None = QUANTILE) -> np.ndarray:
    """Per-frame `quantile` (None: mean) of vertex displacement between frame blocks a and b,
    over at most MAX_SAMPLE evenly strided vertices (a scrambled fraction of the mesh stays
    that fraction of the sample)."""
    out = np.empty(len(a), np.float64)
    step = max(1, a.shape[1] // MAX_SAMPLE)
    for s in range(0, len(a), _BLOCK):
        disp = np.linalg.norm(np.asarray(a[s : s + _BLOCK, ::step], np.float64)
                              - np.asarray(b[s : s + _BLOCK, ::step], np.float64), axis=2)
        out[s : s + _BLOCK] = (disp.mean(axis=1) if quantile is None
                               else np.percentile(disp, quantile, axis=1))
    return out


def motion_outliers(vertices: np.ndarray) -> tuple[list[int], list[int]]:
    """(spike frames, jump transitions t meaning t-1 -> t) of `vertices` `(T, N, 3)`, see the
    module docstring."""
    v = vertices
    if len(v) < 3:
        return [], []
    d = _motion(v[1:], v[:-1])  # d[t-1] is transition t-1 -> t
    m = float(np.median(d))
    floor = 0.1 * m
    big = d > K_MED * m
    d2 = _motion(v[2:], v[:-2])  # frame t in 1..T-2 straight from t-1 to t+1
    lo = np.minimum(d[:-1], d[1:])
    spike = (lo > K_SPIKE * np.maximum(d2, floor)) & big[:-1] & big[1:]
    spikes = [int(t) + 1 for t in np.flatnonzero(spike)]
    in_spike = set(spikes) | {t + 1 for t in spikes}
    d = _motion(v[1:], v[:-1], None)  # whole-body motion for jumps
    m = float(np.median(d))
    prev = np.concatenate([[0.0], d[:-1]])
    nxt = np.concatenate([d[1:], [0.0]])
    jump = (d > K_MED * m) & (d > K_JUMP * np.maximum(np.maximum(prev, nxt), 0.1 * m))
    jumps = [int(t) + 1 for t in np.flatnonzero(jump) if int(t) + 1 not in in_spike]
    # a scrambled first or last frame has only one neighbour: it shows as a jump at the end
    return spikes, jumps


def check_warnings(raw: RawSequence) -> list[str]:
    """Things worth telling the user that do not stop the import."""
    out: list[str] = []
    v, f = raw.vertices, np.asarray(raw.faces, np.int64)
    n = v.shape[1]
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    p = np.asarray(v[0], np.float64)
    area2 = np.linalg.norm(np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]), axis=1)
    scale = float(np.linalg.norm(p.max(0) - p.min(0))) or 1.0
    degenerate = repeated | (area2 <= 1e-12 * scale * scale)
    if degenerate.any():
        idx = np.flatnonzero(degenerate)
        out.append(f"{len(idx)} degenerate face(s) (repeated corner or zero area in frame 0), "
                   f"e.g. face {int(idx[0])}")
    used = np.zeros(n, bool)
    used[f.reshape(-1)] = True
    if not used.all():
        idx = np.flatnonzero(~used)
        out.append(f"{len(idx)} unreferenced vertex(es) (in no face), e.g. vertex {int(idx[0])}")
    spikes, jumps = motion_outliers(v)
    for t in spikes:
        out.append(f"{_frame_label(raw, t)} jumps away from both neighbours and back (more than "
                   f"{K_SPIKE:g}x the motion between its neighbours): likely a scrambled vertex "
                   "order or a corrupt frame")
    for t in jumps:
        out.append(f"{_frame_label(raw, t - 1)} -> {_frame_label(raw, t)} moves more than "
                   f"{K_JUMP:g}x the motion of the neighbouring frames: likely dropped frames or "
                   "a cut")
    return out
