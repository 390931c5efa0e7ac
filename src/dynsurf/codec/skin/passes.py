"""Where the default codec's fit passes over all training and validation frames run: in
this process over arrays (`LocalFrames`), or as tasks over frame chunks on a runner
(`MappedFrames`, frames from disk or a cluster); both give the same results to float
rounding."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from dynsurf.cluster import TaskRunner
from dynsurf.codec.base import (
    CHUNK,
    reconstruction_error,
    training_frames,
)
from dynsurf.codec.frames import FrameView
from dynsurf.codec.mapped import reconstruction_errors_mapped
from dynsurf.codec.skin.decompose import (
    BoneSolver,
    Skin,
    farthest_frames,
    feature_columns,
    select_frames,
    skin_error,
    solve_bones,
)
from dynsurf.codec.skin.latent_skin import LatentSkin
from dynsurf.codec.skin.linear import (
    bone_features,
    combine_moments,
    moments_of,
    pca_from_moments,
    pca_metric,
    pca_past_the_frames,
    weighted_pca,
)
from dynsurf.codec.skin.mapped import (
    bone_moments_mapped,
    residual_entries,
    residual_entries_mapped,
    scan_mapped,
    skin_errors_mapped,
    worst_errors_block,
    worst_errors_mapped,
)
from dynsurf.errors import InputError


class FitFrames(ABC):
    """Where the fit's passes over all training and validation frames run: in this process
    over arrays (`LocalFrames`, the fit as it always was), or as tasks over frame chunks on a
    runner (`MappedFrames`)."""

    shape: tuple[int, int, int]  # of the training frames
    val_frames: int

    @abstractmethod
    def take(self, idx: np.ndarray) -> np.ndarray:
        """The frames `idx (k,)` (sorted, into the training then validation frames: index
        F + j is validation frame j) as an array `(k, N, 3)` float32."""

    @abstractmethod
    def select(self, count: int, seed: int, chunk: int) -> np.ndarray:
        """The fit frames' indices `(count,)`, sorted, drawn from the training and validation
        frames alike (`select_frames`; index F + j is validation frame j): the codec stores
        a latent for every one of them and its max-error target covers them all, so its
        skin is fitted on all of them. Every frame is checked finite."""

    @abstractmethod
    def val_skin_error(self, skin: Skin, chunk: int) -> float | None:
        """Mean skin error with free per-frame bones over the validation frames."""

    @abstractmethod
    def bone_pca(self, skin: Skin, max_dim: int, chunk: int, prior: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Every training and validation frame's bones for `skin` (the latents the model
        stores) compressed by `weighted_pca` (`prior`: `pca_past_the_frames`, directions
        past the frames' span too): `(x0 (4K, 3), basis (d, 4K, 3), singular values (d,),
        skin floor)`, the floor the sum over the frames of their squared vertex error with
        their own bones."""

    @abstractmethod
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """`(lo (3,), hi (3,))` float32 of every vertex of every training frame."""

    @abstractmethod
    def worst_errors(self, codec: LatentSkin, dims: np.ndarray, chunk: int,
                     tau: float) -> np.ndarray:
        """`worst_errors_block` over the training and validation frames, `(3, D)` for the
        latent sizes `dims (D,)`: the largest error, the vertex-frames above `tau` and the
        frames with any."""

    @abstractmethod
    def residuals(self, codec: LatentSkin, tau: float, chunk: int
                  ) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]], float]:
        """`residual_entries` of the training then validation frames: their latents `(T,
        d)`, the residuals above `tau` per frame, the largest error left at or below tau."""

    @abstractmethod
    def round_trip_errors(self, codec: LatentSkin, chunk: int
                          ) -> tuple[float, float | None]:
        """(train, validation) `reconstruction_error` of the codec."""


class LocalFrames(FitFrames):
    def __init__(self, train: np.ndarray, val: np.ndarray | None):
        self.train = training_frames(train, min_frames=2)
        if not np.isfinite(self.train).all():
            bad = int(np.argwhere(~np.isfinite(self.train).all(axis=(1, 2)))[0, 0])
            raise InputError("training frames contain NaN or infinite values", frame=bad)
        self.shape = self.train.shape
        v = _checked_val(val, self.shape)
        self.val = None if v is None else np.asarray(v, np.float32)
        if self.val is not None and not np.isfinite(self.val).all():
            bad = int(np.argwhere(~np.isfinite(self.val).all(axis=(1, 2)))[0, 0])
            raise InputError("validation frames contain NaN or infinite values", frame=bad)
        self.val_frames = 0 if self.val is None else len(self.val)
        self._worst_basis: tuple[LatentSkin, np.ndarray, np.ndarray] | None = None

    def take(self, idx: np.ndarray) -> np.ndarray:
        """As `FitFrames.take`: the frames `idx (k,)` as `(k, N, 3)` float32."""
        return _take(self.train, self.val, idx)

    def select(self, count: int, seed: int, chunk: int) -> np.ndarray:
        """As `FitFrames.select`: the fit frames' indices `(count,)`."""
        parts = [self.train] if self.val is None else [self.train, self.val]
        return select_frames(parts, count, seed)

    def val_skin_error(self, skin: Skin, chunk: int) -> float | None:
        if self.val is None:
            return None
        return float(skin_error(skin, self.val, solve_bones(skin, self.val)).mean())

    def bone_pca(self, skin: Skin, max_dim: int, chunk: int, prior: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """As `FitFrames.bone_pca`: `(x0 (4K, 3), basis (d, 4K, 3), singular values (d,), skin
        floor)`."""
        train = self._all()
        X = solve_bones(skin, train)
        M = skin.matrix()
        if prior:
            L = pca_metric(M)
            x0, basis, sv = pca_past_the_frames(L, moments_of(bone_features(L, X)), max_dim)
        else:
            x0, basis, sv = weighted_pca(M, X, max_dim)
        floor = sum(float(np.sum((M @ X[t] - train[t]) ** 2)) for t in range(len(train)))
        return x0, basis, sv, floor

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """As `FitFrames.bounds`: `(lo (3,), hi (3,))` float32."""
        pts = self.train.reshape(-1, 3)
        return pts.min(0), pts.max(0)

    def _all(self) -> np.ndarray:
        return self.train if self.val is None else np.concatenate([self.train, self.val])

    def worst_errors(self, codec: LatentSkin, dims: np.ndarray, chunk: int,
                     tau: float) -> np.ndarray:
        """As `FitFrames.worst_errors`: `(3, D)` for the latent sizes `dims (D,)`."""
        if self._worst_basis is None or self._worst_basis[0] is not codec:
            self._worst_basis = (codec, *_worst_basis(codec))  # one QR for every step
        _, mean, q = self._worst_basis
        return worst_errors_block(mean, q, self._all(), dims, tau)

    def residuals(self, codec: LatentSkin, tau: float, chunk: int
                  ) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]], float]:
        """As `FitFrames.residuals`: latents `(T, d)`, per-frame residuals, the largest error
        left."""
        return residual_entries(codec, self._all(), tau)

    def round_trip_errors(self, codec: LatentSkin, chunk: int
                          ) -> tuple[float, float | None]:
        return (reconstruction_error(codec, self.train),
                None if self.val is None else reconstruction_error(codec, self.val))


class MappedFrames(FitFrames):
    def __init__(self, train: np.ndarray | FrameView, val: np.ndarray | FrameView | None,
                 runner: TaskRunner):
        self.runner = runner
        self.train = FrameView.of(train)
        if len(self.train) < 2:
            raise InputError(f"training frames must be (F >= 2, N, 3), got {self.train.shape}")
        self.shape = self.train.shape
        v = _checked_val(val, self.shape)
        self.val = None if v is None else FrameView.of(v)
        self.val_frames = 0 if self.val is None else len(self.val)
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None
        self._worst_basis: tuple[LatentSkin, np.ndarray, np.ndarray] | None = None

    def take(self, idx: np.ndarray) -> np.ndarray:
        """As `FitFrames.take`: the frames `idx (k,)` as `(k, N, 3)` float32."""
        return _take(self.train, self.val, idx)

    def select(self, count: int, seed: int, chunk: int) -> np.ndarray:
        """As `FitFrames.select`: the fit frames' indices `(count,)`."""
        F, N, _ = self.shape
        T = F + self.val_frames
        cols = feature_columns(N, seed) if count < T else None
        scan = scan_mapped(self.runner, self.train, cols, chunk)  # checks finite, too
        self._bounds = (scan.lo, scan.hi)  # of the training frames (`bounds`)
        feats = [scan.features]
        if self.val is not None:
            feats.append(scan_mapped(self.runner, self.val, cols, chunk, "validation").features)
        if cols is None:
            return np.arange(T)
        return farthest_frames(np.concatenate([f for f in feats if f is not None]), count)

    def val_skin_error(self, skin: Skin, chunk: int) -> float | None:
        if self.val is None:
            return None
        return float(skin_errors_mapped(self.runner, BoneSolver.of(skin), self.val,
                                        chunk).mean())

    def bone_pca(self, skin: Skin, max_dim: int, chunk: int, prior: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """As `FitFrames.bone_pca`: `(x0 (4K, 3), basis (d, 4K, 3), singular values (d,), skin
        floor)`."""
        solver = BoneSolver.of(skin)
        L = pca_metric(solver.M)
        moments, floors = bone_moments_mapped(self.runner, solver, L, self.train, chunk)
        if self.val is not None:
            val_moments, val_floors = bone_moments_mapped(self.runner, solver, L, self.val,
                                                          chunk)
            moments = combine_moments(moments, val_moments)
            floors = np.concatenate([floors, val_floors])
        x0, basis, sv = (pca_past_the_frames(L, moments, max_dim) if prior
                         else pca_from_moments(L, moments, max_dim))
        return x0, basis, sv, sum(floors.tolist())

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """As `FitFrames.bounds`: `(lo (3,), hi (3,))` float32."""
        if self._bounds is None:
            scan = scan_mapped(self.runner, self.train, None, CHUNK)
            self._bounds = (scan.lo, scan.hi)
        return self._bounds

    def worst_errors(self, codec: LatentSkin, dims: np.ndarray, chunk: int,
                     tau: float) -> np.ndarray:
        """As `FitFrames.worst_errors`: `(3, D)` for the latent sizes `dims (D,)`."""
        if self._worst_basis is None or self._worst_basis[0] is not codec:
            self._worst_basis = (codec, *_worst_basis(codec))
        _, mean, q = self._worst_basis
        views = [self.train] if self.val is None else [self.train, self.val]
        return worst_errors_mapped(self.runner, mean, q, views, dims, chunk, tau)

    def residuals(self, codec: LatentSkin, tau: float, chunk: int
                  ) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]], float]:
        """As `FitFrames.residuals`: latents `(T, d)`, per-frame residuals, the largest error
        left."""
        codec._projection()  # built once here, not on every worker
        views = [self.train] if self.val is None else [self.train, self.val]
        return residual_entries_mapped(self.runner, codec, views, chunk, tau)

    def round_trip_errors(self, codec: LatentSkin, chunk: int
                          ) -> tuple[float, float | None]:
        codec._projection()  # built once here, not on every worker
        errs = [reconstruction_errors_mapped(self.runner, codec, v, chunk)
                for v in ([self.train] if self.val is None else [self.train, self.val])]
        means = [float(e.mean()) if len(e) else math.nan for e in errs]
        return means[0], (means[1] if len(means) > 1 else None)


def _checked_val(val: np.ndarray | FrameView | None, shape: tuple[int, int, int]
                 ) -> np.ndarray | FrameView | None:
    """`val` (None when empty), or an InputError when its frames do not match `shape`."""
    if val is None or len(val) == 0:
        return None
    if tuple(val.shape[1:]) != tuple(shape[1:]):
        raise InputError(f"validation frames {tuple(val.shape)} do not match training "
                         f"{tuple(shape)}")
    return val


def _take(train: np.ndarray | FrameView, val: np.ndarray | FrameView | None,
          idx: np.ndarray) -> np.ndarray:
    """The frames `idx (k,)` (sorted; F + j is `val`'s frame j) of `train (F, N, 3)` then
    `val (V, N, 3)`, as `(k, N, 3)` float32."""
    idx = np.asarray(idx, np.int64)
    F = len(train)
    inner = idx[idx < F]
    if val is None or len(inner) == len(idx):
        return np.asarray(train[inner], np.float32)
    return np.concatenate([np.asarray(train[inner], np.float32),
                           np.asarray(val[idx[idx >= F] - F], np.float32)])


def _worst_basis(codec: LatentSkin) -> tuple[np.ndarray, np.ndarray]:
    """`(mean (3N,), q (3N, d))` float64: the dense expansion's mean and an orthonormal basis
    of its span, `q[:, :j]` spanning the first j components (one QR gives every size)."""
    mean32, dense32 = codec._dense_expansion()
    q, _ = np.linalg.qr(dense32.astype(np.float64).T)
    return mean32.astype(np.float64), q

