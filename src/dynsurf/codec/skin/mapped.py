"""The default codec's passes over all training and validation frames, as map-reduce over
frame chunks on a `dynsurf.cluster.TaskRunner` (see `codec/mapped.py` for the rules: small
items, shared handles, partials combined in chunk order).

What is distributed (each pass reads every frame of a view once, a chunk per task):

- `scan_mapped`: the finite check, the bounding box and the frame features that the fit
  frames are farthest-point sampled from (training and validation frames alike);
- `skin_errors_mapped`: the skin's error with free per-frame bones (validation, each sweep);
- `bone_moments_mapped`: every training frame's bones solved (`BoneSolver`) and reduced to
  the moments of the bone PCA, plus the skin floor per frame;
- `worst_errors_mapped`: the max-error scan's largest vertex error at several latent sizes;
- `residual_entries_mapped`: every frame's latent and the residuals the corrective stores.

The sweeps themselves run on the (bounded) fit frames in the driver: their sums are small."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dynsurf.cluster import TaskRunner
from dynsurf.codec.frames import FrameView
from dynsurf.codec.mapped import chunk_ranges, in_order
from dynsurf.codec.skin.decompose import BoneSolver
from dynsurf.codec.skin.linear import Moments, bone_features, combine_moments, moments_of
from dynsurf.errors import InputError


# ---------------------------------------------------------------------- scan
@dataclass(frozen=True)
class Scan:
    """What one pass over a view's frames finds: `lo`, `hi (3,)` float32 the bounding
    box of every vertex of every frame, `features (F, 3 * len(cols))` float32 the positions of
    the feature vertices (`dynsurf_skin.feature_columns`; None when none were asked)."""

    lo: np.ndarray
    hi: np.ndarray
    features: np.ndarray | None


def _scan_task(item: tuple[FrameView, np.ndarray | None, int, int]
               ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray | None]:
    view, cols, a, b = item
    block = view[a:b]
    finite = np.isfinite(block).all(axis=(1, 2))
    if not finite.all():
        return a + int(np.argmin(finite)), np.zeros(3, np.float32), np.zeros(3, np.float32), None
    pts = block.reshape(-1, 3)
    feat = None if cols is None else block[:, cols].reshape(len(block), -1)
    return -1, pts.min(axis=0), pts.max(axis=0), feat


def scan_mapped(runner: TaskRunner, view: FrameView, cols: np.ndarray | None, size: int,
                what: str = "training") -> Scan:
    """One pass over `view`'s frames `(F, N, 3)` in chunks of `size`: an InputError naming the
    first frame with a NaN or infinite value (of the `what` frames), else the bounding box
    and (for feature vertices `cols (c,)`) the features `(F, 3c)` float32."""
    shared = runner.share(view)
    ranges = chunk_ranges([len(view)], size)
    items = [(shared, cols, a, b) for _, a, b in ranges]
    lo = np.full(3, np.inf, np.float32)
    hi = np.full(3, -np.inf, np.float32)
    feat = None if cols is None else np.empty((len(view), 3 * len(cols)), np.float32)
    for (_, a, b), (bad, blo, bhi, bfeat) in zip(
            ranges, in_order(runner, _scan_task, items, label="scan"), strict=True):
        if bad >= 0:
            raise InputError(f"{what} frames contain NaN or infinite values", frame=bad)
        lo, hi = np.minimum(lo, blo), np.maximum(hi, bhi)
        if feat is not None and bfeat is not None:
            feat[a:b] = bfeat
    return Scan(lo, hi, feat)


# ---------------------------------------------------------------------- skin error
def _skin_error_task(item: tuple[BoneSolver, FrameView, int, int]) -> np.ndarray:
    solver, view, a, b = item
    block = view[a:b]
    return solver.errors(block, solver.solve(block))


def skin_errors_mapped(runner: TaskRunner, solver: BoneSolver, view: FrameView, size: int
                       ) -> np.ndarray:
    """Per-frame mean vertex distance `(F,)` of the frames `(F, N, 3)` of `view` from the
    skin with each frame's own least-squares bones (`skin_error(skin, f, solve_bones(skin,
    f))`), in chunks of `size` frames."""
    shared_solver, shared_view = runner.share(solver), runner.share(view)
    items = [(shared_solver, shared_view, a, b) for _, a, b in chunk_ranges([len(view)], size)]
    parts = list(in_order(runner, _skin_error_task, items, label="skin error"))
    return np.concatenate(parts) if parts else np.zeros(0)


# ---------------------------------------------------------------------- bone PCA
def _moments_task(item: tuple[BoneSolver, np.ndarray, FrameView, int, int]
                  ) -> tuple[Moments, np.ndarray]:
    solver, L, view, a, b = item
    block = view[a:b]
    X = solver.solve(block)
    floor = np.array([float(np.sum((solver.M @ X[t] - block[t]) ** 2)) for t in range(len(X))])
    return moments_of(bone_features(L, X)), floor


def bone_moments_mapped(runner: TaskRunner, solver: BoneSolver, L: np.ndarray,
                        view: FrameView, size: int) -> tuple[Moments, np.ndarray]:
    """Every frame of `view` `(F, N, 3)` gets its least-squares bones; returns the moments
    `(F, mean (12K,), scatter (12K, 12K))` of their features in the PCA metric `L (4K, 4K)`
    (combined in chunk order) and the skin floor per frame `(F,)`: the squared vertex error
    of the frame with its own bones. Nothing of size F x K is held."""
    shared_solver, shared_view = runner.share(solver), runner.share(view)
    shared_L = runner.share(L)
    items = [(shared_solver, shared_L, shared_view, a, b)
             for _, a, b in chunk_ranges([len(view)], size)]
    K12 = 3 * solver.M.shape[1]
    total: Moments = (0, np.zeros(K12), np.zeros((K12, K12)))
    floors = []
    for m, floor in in_order(runner, _moments_task, items, label="bone moments"):
        total = combine_moments(total, m)
        floors.append(floor)
    return total, (np.concatenate(floors) if floors else np.zeros(0))


# ---------------------------------------------------------------------- max error
def worst_errors_block(mean: np.ndarray, q: np.ndarray, frames: np.ndarray,
                       dims: np.ndarray, tau: float = np.inf) -> np.ndarray:
    """Frames `(T, N, 3)` projected (least squares) onto the first `dims[i]` columns of the
    orthonormal basis `q (3N, d)` around `mean (3N,)`, float64, `_WORST_FLOATS` values at a
    time: `(3, len(dims))` rows the largest vertex error, the number of vertex-frames whose
    error exceeds `tau` and the number of frames with any (what a corrective would store)."""
    out = np.zeros((3, len(dims)))
    block = max(1, _WORST_FLOATS // max(1, q.shape[0]))
    for a in range(0, len(frames), block):
        x = np.asarray(frames[a : a + block], np.float64).reshape(-1, q.shape[0]) - mean
        c = x @ q
        for i, d in enumerate(dims):
            res = x - c[:, :d] @ q[:, :d].T
            err = np.sqrt(np.sum(res.reshape(len(x), -1, 3) ** 2, axis=-1))  # (b, N)
            out[0, i] = max(out[0, i], float(err.max()))
            over = err > tau
            out[1, i] += float(over.sum())
            out[2, i] += float(over.any(axis=1).sum())
    return out


#: values of one block of frames in `worst_errors_block` (bounds its float64 temporaries)
_WORST_FLOATS = 4_000_000


def _worst_task(item: tuple[np.ndarray, np.ndarray, FrameView, np.ndarray, float, int, int]
                ) -> np.ndarray:
    mean, q, view, dims, tau, a, b = item
    return worst_errors_block(mean, q, view[a:b], dims, tau)


def worst_errors_mapped(runner: TaskRunner, mean: np.ndarray, q: np.ndarray,
                        views: Sequence[FrameView], dims: np.ndarray, size: int,
                        tau: float = np.inf) -> np.ndarray:
    """`worst_errors_block` over every frame `(T_s, N, 3)` of `views`, in chunks of `size`
    frames, with `mean (3N,)`, `q (3N, d)` and the sizes `dims (k,)`: `(3, k)` the largest
    vertex error, the vertex-frames above `tau` and the frames with any, at each latent size
    (a max and two counts: exact in any order)."""
    shared_mean, shared_q = runner.share(mean), runner.share(q)
    shared_views = [runner.share(v) for v in views]
    items = [(shared_mean, shared_q, shared_views[s], dims, tau, a, b)
             for s, a, b in chunk_ranges([len(v) for v in views], size)]
    out = np.zeros((3, len(dims)))
    for w in in_order(runner, _worst_task, items, label="max error"):
        out[0] = np.maximum(out[0], w[0])
        out[1:] += w[1:]
    return out


def _residual_task(item: tuple[object, FrameView, float, int, int]
                   ) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]], float]:
    codec, view, tau, a, b = item
    return residual_entries(codec, view[a:b], tau)


def residual_entries(codec: object, frames: np.ndarray, tau: float
                     ) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]], float]:
    """Frames `(T, N, 3)` encoded and decoded by `codec` (its `encode`/`decode`, so exactly
    the latents a model stores): `(latents (T, d), [(frame, vertices (e,), residuals (e, 3))
    for the frames with a vertex error above tau], the largest error at or below tau)`."""
    z = np.asarray(codec.encode(frames), np.float32)  # type: ignore[attr-defined]
    rec = np.asarray(codec.decode(z), np.float64)  # type: ignore[attr-defined]
    res = np.asarray(frames, np.float64) - rec
    err = np.sqrt((res**2).sum(axis=-1))  # (T, N)
    out = []
    for t in np.nonzero((err > tau).any(axis=1))[0].tolist():
        v = np.nonzero(err[t] > tau)[0]
        out.append((t, v, res[t, v]))
    kept = np.where(err > tau, 0.0, err)
    return z, out, float(kept.max()) if kept.size else 0.0


def residual_entries_mapped(runner: TaskRunner, codec: object, views: Sequence[FrameView],
                            size: int, tau: float
                            ) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]],
                                       float]:
    """`residual_entries` over every frame `(T_s, N, 3)` of `views` (in order) in chunks of
    `size` frames: latents `(sum T_s, d)`, the entries (frame numbers counted across the
    views; vertices `(e,)`, residuals `(e, 3)`) and the largest error left at or below tau."""
    shared = [runner.share(v) for v in views]
    ranges = chunk_ranges([len(v) for v in views], size)
    starts = np.concatenate([[0], np.cumsum([len(v) for v in views])])
    shared_codec = runner.share(codec)
    items = [(shared_codec, shared[s], tau, a, b) for s, a, b in ranges]
    zs, entries, kept = [], [], 0.0
    for (s, a, _), (z, e, k) in zip(ranges, in_order(runner, _residual_task, items,
                                                      label="corrective"), strict=True):
        zs.append(z)
        entries += [(int(starts[s] + a + t), v, r) for t, v, r in e]
        kept = max(kept, k)
    return np.concatenate(zs), entries, kept
