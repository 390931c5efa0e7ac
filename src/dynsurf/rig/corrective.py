"""Pose to surface: the corrective that puts a capture's non-rigid detail (cloth, muscle,
flesh) back on top of the rig's skinning, as a function of the pose.

What the skinning misses is measured in rest space: each captured frame is *unskinned*
(`unskin`: the inverse of linear blend skinning, vertex by vertex), so its residual
`D_t = unskin(captured_t) - rest` (N, 3) is a shape the skinning turns into exactly the
captured surface.

Local, as SMPL's pose blend shapes and pose-space deformation are meant to be (and as STAR,
Osman et al. 2020, makes them, to stop "moving one elbow bulges the other"): the residual is
split by the skin weights into one part per joint, `E_j = w_j * D` (a partition of unity:
the parts sum to D), and each part depends only on the joints near it: the joints its
vertices are skinned to, their parents and the joint's children (`region_joints`). Each
part is compressed to a few shapes (a PCA; the `components` budget, K <= `MAX_COMPONENTS`
glTF morph targets in all, goes to the parts' largest eigenvalues), and its coefficients are
regressed on the rotations of *its* joints only, by one of three regressors (the issue's
candidates):

- ``linear``: SMPL's pose blend shapes (Loper et al. 2015), coefficients linear in the
  rotation features `(R_j - I)` of the part's joints, fitted by ridge regression;
- ``rbf``: pose-space deformation (Lewis et al. 2000), a Gaussian radial basis function
  interpolation of the captured coefficients over the captured poses of the part's joints;
- ``hybrid``: the linear blend shapes plus the RBF of what they leave.

The fit scores every candidate on the captured frames it holds out of its own fit (the tail
of each motion), part by part, and keeps for each part the best one, or nothing (skinning
alone) where nothing beats it (kind ``local``); a single regressor for every part is also
scored, and the best overall is kept.

Graceful far from the capture, region by region: each part's terms (linear and RBF) fade
out with the distance from *its* joints' rotations to the nearest captured rotations of those
joints, and its coefficients are clipped to the range the captured frames span.
So a pose with one limb unlike anything captured gets the skinning alone on that limb (and
its neighbours' parts that see it), and keeps the captured detail everywhere else."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NotRequired, TypedDict

import numpy as np

from dynsurf.errors import FormatError, InvalidValueError
from dynsurf.manifest import JsonObject
from dynsurf.rig.skeleton import Poses, Skeleton, SkinWeights, forward_kinematics

#: morph targets a corrective may have (a GLB carries each as N x 3 floats)
MAX_COMPONENTS = 64
#: regressor kinds that can be forced, in the order the fit tries them
KINDS = ("linear", "rbf", "hybrid")
#: every kind a fitted corrective may have: "local" is each part its own best regressor
STORED_KINDS = (*KINDS, "local")
#: how the residual is split: "local" one part per joint, "whole" one part seeing every
#: joint (the global pose blend shapes), "auto" both scored and the better kept
STRUCTURES = ("auto", "local", "whole")
#: RBF centres at most (a longer capture uses every k-th captured pose as a centre)
MAX_CENTRES = 1500
#: fraction of each motion's captured frames (its tail) the fit holds out to choose
VALIDATION_FRACTION = 0.2
#: share of a part's held-out squared error a regressor must cut for the part to keep it
#: (below it, the part is skinning alone: a gain within the noise of the choice is none)
MARGIN = 0.02
#: a part's terms are whole up to FADE[0] and gone from FADE[1] typical captured-pose
#: spacings (`_spacing`) from the nearest captured pose of its joints
FADE = (2.0, 6.0)
#: least skin weight for a vertex to count a joint among its influences (`region_joints`)
INFLUENCE = 0.1


def pose_features(poses: Poses) -> np.ndarray:
    """SMPL's pose features: `(R_j - I)` of every non-root joint, flattened: `(T, F)`
    float64 with F = 9 (J - 1) (zero at the rest pose; the root's rotation is the
    character's heading, not its shape, so it is left out)."""
    m = poses.matrices()[:, 1:]  # (T, J-1, 3, 3)
    return (m - np.eye(3)).reshape(poses.num_frames, -1)


def unskin(world: np.ndarray, skeleton: Skeleton, skin: SkinWeights, poses: Poses,
           ) -> np.ndarray:
    """The rest-space shape whose skinning is `world` (T, N, 3): for each vertex, the blended
    joint transform `v = M r + b` (M = sum_k w_k R_k, b = sum_k w_k (q_k - R_k p_k)) solved
    for r (a least-squares solve, so a degenerate blend does not blow up). Returns the rest
    shapes `(T, N, 3)` float64."""
    g, q = forward_kinematics(skeleton, poses)
    p = skeleton.rest_positions()
    T, N = poses.num_frames, skin.num_vertices
    if world.shape != (T, N, 3):
        raise InvalidValueError(f"frames must be ({T}, {N}, 3) for these poses and skin, got "
                                f"{world.shape}")
    out = np.empty((T, N, 3))
    idx, w = skin.index, skin.weight.astype(np.float64)
    for t in range(T):
        Rj = g[t][idx]  # (N, K, 3, 3)
        bj = q[t][idx] - np.einsum("nkab,nkb->nka", Rj, p[idx])  # (N, K, 3)
        M = np.einsum("nk,nkab->nab", w, Rj)
        b = np.einsum("nk,nka->na", w, bj)
        y = world[t].astype(np.float64) - b
        Mt = np.transpose(M, (0, 2, 1))
        A = Mt @ M + 1e-9 * np.eye(3)
        out[t] = np.linalg.solve(A, np.einsum("nab,nb->na", Mt, y)[..., None])[..., 0]
    return out


def _pairwise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances `(A, B)` between rows of `a` (A, F) and `b` (B, F)."""
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    return np.sqrt(np.maximum(d2, 0.0))


def _fade(d: np.ndarray, near: float, far: float) -> np.ndarray:
    """1 up to `near`, 0 from `far`, smooth (cubic) between: `(T,)` from distances `(T,)`."""
    if far <= near:
        return (d <= near).astype(np.float64)
    s = np.clip((far - d) / (far - near), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def region_joints(skeleton: Skeleton, skin: SkinWeights) -> tuple[np.ndarray, np.ndarray]:
    """The corrective's parts, one per joint: `membership` `(J, N)` float64 (joint j's skin
    weight of every vertex: the parts sum to one at each vertex) and `masks` `(J, F)` bool
    (F = 9 (J - 1), the `pose_features` each part sees): the rotations of the joints its
    vertices are skinned to (weight >= `INFLUENCE`), of their parents and of the joint's
    children. The root's rotation is the heading, never a feature; a part that would see
    no feature (a one-joint skeleton) sees them all."""
    J, N = skeleton.num_joints, skin.num_vertices
    w = np.zeros((N, J))
    np.add.at(w, (np.arange(N)[:, None], skin.index), skin.weight.astype(np.float64))
    parents = np.asarray(skeleton.parents)
    masks = np.zeros((J, 9 * (J - 1)), dtype=bool)
    for j in range(J):
        on = w[:, j] > 0
        near = {j, *np.flatnonzero((w[on] >= INFLUENCE).any(axis=0)).tolist()}
        near |= {int(parents[k]) for k in near if parents[k] >= 0}
        near |= set(skeleton.children(j))
        for k in near:
            if k >= 1:  # pose_features leave joint 0, the root, out
                masks[j, 9 * (k - 1):9 * k] = True
        if not masks[j].any():
            masks[j] = True
    return w.T.copy(), masks


def _part_coefficients(fq: np.ndarray, centres: np.ndarray, lin: np.ndarray, rbf: np.ndarray,
                       scale: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """One part's coefficients `(T, k)` for its pose features `fq` (T, Fr): the linear term
    `lin` (Fr + 1, k) plus the Gaussian RBF `rbf` (M, k) at `centres` (M, Fr), both faded
    with the distance to the nearest centre, clipped to `lo`/`hi` (k,); `scale` = (sigma,
    fade near, fade far)."""
    sigma, near, far = (float(x) for x in scale)
    d = _pairwise(fq, centres)  # (T, M)
    fade = _fade(d.min(axis=1), near, far)
    out = np.zeros((fq.shape[0], lin.shape[1]))
    if lin.any():
        out += fade[:, None] * (np.concatenate([fq, np.ones((fq.shape[0], 1))], axis=1) @ lin)
    if rbf.any():
        out += fade[:, None] * (np.exp(-0.5 * (d / sigma) ** 2) @ rbf)
    return np.clip(out, lo, hi)


class CorrectiveParams(TypedDict):
    """A corrective's scalar fields: rig.json's `corrective` entry (rig/store.py's SCHEMA
    checks them on open); the arrays are corrective.npz."""

    kind: str
    components: int
    sigma: float
    fade_near: float
    fade_far: float
    #: fit figures (candidates' validation scores, ...)
    figures: NotRequired[JsonObject]


@dataclass(frozen=True, eq=False)
class PoseCorrective:
    """A fitted corrective (the `dynsurf.rig.rig.Corrective` protocol): `basis` (K, N, 3)
    float32 rest-space shapes; `kind` (one of `STORED_KINDS`); `centres` (M, F) float64 the
    captured poses' features; `rbf_weights` (M, K) and `linear_weights` (F + 1, K) (zeros
    where a part has no such term); `sigma`, `fade_near`, `fade_far` the whole-pose RBF width
    and fade distances (descriptive; the parts' own are in `scales`); `lo`/`hi` (K,) the
    coefficients' bounds; `region` (K,) int the part of each shape, `masks` (R, F) bool the
    features each part sees, `scales` (R, 3) each part's sigma, fade_near, fade_far (None:
    one part seeing every feature, at the scalar sigma and fades)."""

    basis: np.ndarray
    kind: str
    centres: np.ndarray
    rbf_weights: np.ndarray
    linear_weights: np.ndarray
    sigma: float
    fade_near: float
    fade_far: float
    lo: np.ndarray
    hi: np.ndarray
    figures: dict[str, Any] = field(default_factory=dict)
    region: np.ndarray | None = None
    masks: np.ndarray | None = None
    scales: np.ndarray | None = None

    def __post_init__(self) -> None:
        b = np.asarray(self.basis, dtype=np.float32)
        if b.ndim != 3 or b.shape[2] != 3 or not 1 <= b.shape[0] <= MAX_COMPONENTS:
            raise FormatError(f"corrective basis must be (K <= {MAX_COMPONENTS}, N, 3), got "
                              f"{b.shape}")
        K = b.shape[0]
        if self.kind not in STORED_KINDS:
            raise FormatError(f"corrective kind {self.kind!r} is not one of "
                              f"{', '.join(STORED_KINDS)}")
        c = np.asarray(self.centres, dtype=np.float64)
        if c.ndim != 2 or c.shape[0] < 1:
            raise FormatError(f"corrective centres must be (M, F), got {c.shape}")
        M, F = c.shape
        shapes = {"rbf_weights": (M, K), "linear_weights": (F + 1, K), "lo": (K,), "hi": (K,)}
        for name, shape in shapes.items():
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != shape or not np.isfinite(a).all():
                raise FormatError(f"corrective {name} must be finite {shape}, got {a.shape}")
            object.__setattr__(self, name, a)
        if not np.isfinite(b).all() or not np.isfinite(c).all():
            raise FormatError("corrective basis/centres hold NaN or infinite values")
        for name in ("sigma", "fade_near", "fade_far"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise FormatError(f"corrective {name} must be a positive number, got {v}")
        if (self.lo > self.hi).any():
            raise FormatError("corrective bounds: lo above hi")
        region = np.zeros(K, np.int64) if self.region is None else np.asarray(self.region)
        masks = (np.ones((1, F), bool) if self.masks is None else np.asarray(self.masks))
        scales = (np.array([[self.sigma, self.fade_near, self.fade_far]])
                  if self.scales is None else np.asarray(self.scales, dtype=np.float64))
        if masks.ndim != 2 or masks.shape[1] != F or masks.shape[0] < 1 or not np.isin(
                masks, (0, 1)).all():
            raise FormatError(f"corrective masks must be 0/1 (R, {F}), got {masks.shape}")
        R = masks.shape[0]
        if region.shape != (K,) or region.dtype.kind not in "iu" or (
                K and (region.min() < 0 or region.max() >= R)):
            raise FormatError(f"corrective region must be ({K},) part numbers below {R}")
        if scales.shape != (R, 3) or not np.isfinite(scales).all() or (scales <= 0).any():
            raise FormatError(f"corrective scales must be positive finite ({R}, 3), got "
                              f"{scales.shape}")
        object.__setattr__(self, "basis", b)
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "region", region.astype(np.int64))
        object.__setattr__(self, "masks", masks.astype(bool))
        object.__setattr__(self, "scales", scales)

    @property
    def num_components(self) -> int:
        return int(self.basis.shape[0])

    @property
    def num_features(self) -> int:
        return int(self.centres.shape[1])

    def _features(self, poses: Poses) -> np.ndarray:
        f = pose_features(poses)
        if f.shape[1] != self.num_features:
            raise InvalidValueError(f"poses have {poses.num_joints} joints, the corrective "
                                    f"was fitted for {self.num_features // 9 + 1}")
        return f

    def coefficients(self, poses: Poses) -> np.ndarray:
        """Per-frame weights of each basis shape `(T, K)` float32 for `poses`."""
        return _predict(self, self._features(poses)).astype(np.float32)

    def nearest_distance(self, poses: Poses) -> np.ndarray:
        """Distance `(T,)` from each whole pose to the nearest captured pose (all features)."""
        return _pairwise(self._features(poses), self.centres).min(axis=1)

    def region_distances(self, poses: Poses) -> np.ndarray:
        """Distance `(T, R)` from each pose of each part's joints to the nearest captured
        pose of those joints (what each part fades with)."""
        f = self._features(poses)
        assert self.masks is not None
        return np.stack([_pairwise(f[:, m], self.centres[:, m]).min(axis=1)
                         for m in self.masks], axis=1)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The payload arrays (what `from_arrays` reads back): basis `(K, N, 3)` float32,
        centres `(M, F)`, rbf_weights `(M, K)`, linear_weights `(F + 1, K)`, lo/hi `(K,)`
        float64, region `(K,)` int32, masks `(R, F)` uint8, scales `(R, 3)` float64."""
        assert self.region is not None and self.masks is not None and self.scales is not None
        return {"basis": self.basis, "centres": self.centres, "rbf_weights": self.rbf_weights,
                "linear_weights": self.linear_weights, "lo": self.lo, "hi": self.hi,
                "region": self.region.astype(np.int32), "masks": self.masks.astype(np.uint8),
                "scales": self.scales}

    def params(self) -> CorrectiveParams:
        """The scalar fields (rig.json's `corrective` entry)."""
        return {"kind": self.kind, "components": self.num_components, "sigma": self.sigma,
                "fade_near": self.fade_near, "fade_far": self.fade_far,
                "figures": self.figures}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], params: CorrectiveParams
                    ) -> PoseCorrective:
        """The corrective of `to_arrays`' arrays (basis `(K, N, 3)`, centres `(M, F)`, ...;
        region/masks/scales optional: a corrective of one part) and `params`' scalars, every
        shape and value checked (FormatError otherwise)."""
        return cls(arrays["basis"], str(params["kind"]), arrays["centres"],
                   arrays["rbf_weights"], arrays["linear_weights"], float(params["sigma"]),
                   float(params["fade_near"]), float(params["fade_far"]), arrays["lo"],
                   arrays["hi"], dict(params.get("figures", {})), arrays.get("region"),
                   arrays.get("masks"), arrays.get("scales"))


def _predict(c: PoseCorrective, f: np.ndarray) -> np.ndarray:
    """Coefficients `(T, K)` float64 of the pose features `f` (T, F), part by part."""
    assert c.region is not None and c.masks is not None and c.scales is not None
    out = np.zeros((f.shape[0], c.num_components))
    for r in np.unique(c.region):
        cols = np.flatnonzero(c.region == r)
        m = c.masks[r]
        rows = np.append(np.flatnonzero(m), c.num_features)
        out[:, cols] = _part_coefficients(f[:, m], c.centres[:, m],
                                          c.linear_weights[np.ix_(rows, cols)],
                                          c.rbf_weights[:, cols], c.scales[r], c.lo[cols],
                                          c.hi[cols])
    return out


# ------------------------------------------------------------------------------ fitting
def _ridge(X: np.ndarray, Y: np.ndarray, lam: float) -> np.ndarray:
    """Ridge weights `(F + 1, K)` of Y (T, K) on [X, 1] (T, F + 1); the bias unpenalised."""
    A = np.concatenate([X, np.ones((X.shape[0], 1))], axis=1)
    reg = lam * np.eye(A.shape[1])
    reg[-1, -1] = 0.0
    return np.linalg.solve(A.T @ A + reg, A.T @ Y)


def _rbf_weights(centres: np.ndarray, f: np.ndarray, Y: np.ndarray, sigma: float
                 ) -> np.ndarray:
    """Gaussian RBF weights `(M, K)` at `centres` (M, F) fitting Y (T, K) at the poses `f`
    (T, F): the interpolation when the centres are the poses, least squares otherwise;
    lightly regularised (a near-duplicate pose does not make the system singular)."""
    Phi = np.exp(-0.5 * (_pairwise(f, centres) / sigma) ** 2)  # (T, M)
    if Phi.shape[0] == Phi.shape[1]:
        return np.linalg.solve(Phi + 1e-6 * np.eye(len(Phi)), Y)
    return np.linalg.solve(Phi.T @ Phi + 1e-6 * np.eye(Phi.shape[1]), Phi.T @ Y)


def _spacing(f: np.ndarray, groups: np.ndarray, gap: int = 3) -> float:
    """Typical distance `float` from a captured pose (features `f` (T, F)) to the nearest
    other captured pose at least `gap` frames away in its motion (`groups` (T,) the motion
    of each frame): the scale of 'near a captured pose'."""
    d = _pairwise(f, f)
    t = np.arange(len(f))
    same = (groups[:, None] == groups[None, :]) & (np.abs(t[:, None] - t[None, :]) < gap)
    d[same] = np.inf
    nn = d.min(axis=1)
    nn = nn[np.isfinite(nn)]
    s = float(np.median(nn)) if nn.size else 0.0
    return s if s > 1e-9 else 1e-3


def _rms(a: np.ndarray) -> float:
    """Root mean square vertex distance of `a` (T, 3N) rest-space errors."""
    return float(np.sqrt((a.reshape(a.shape[0], -1, 3) ** 2).sum(-1).mean())) if a.size else 0.0


def _split(groups: np.ndarray, fraction: float) -> np.ndarray:
    """Boolean `(T,)`: True for the frames the fit holds out (the tail of each motion with
    at least 5 frames)."""
    held = np.zeros(len(groups), dtype=bool)
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        n = int(round(fraction * len(idx)))
        if len(idx) >= 5 and n >= 1:
            held[idx[-n:]] = True
    return held


@dataclass(frozen=True)
class _Candidate:
    kind: str
    lam: float = 0.0
    sigma_scale: float = 1.0

    @property
    def label(self) -> str:
        if self.kind == "linear":
            return f"linear lam={self.lam:g}"
        if self.kind == "rbf":
            return f"rbf sigma={self.sigma_scale:g}"
        return f"hybrid lam={self.lam:g} sigma={self.sigma_scale:g}"


@dataclass
class _Part:
    """One part of the residual: joint `joint`, its vertices `support` (s,), its membership
    weights there `(s,)`, the features it sees `mask` (F,) and its PCA basis `B` (k, 3 s)."""

    joint: int
    support: np.ndarray
    weight: np.ndarray
    mask: np.ndarray
    B: np.ndarray

    def residual(self, D: np.ndarray) -> np.ndarray:
        """This part's share `(T, 3 s)` of the rest-space residuals D (T, N, 3)."""
        return (self.weight[None, :, None] * D[:, self.support]).reshape(len(D), -1)


def _parts(D: np.ndarray, membership: np.ndarray, masks: np.ndarray, budget: int,
           joints: Sequence[int] | None = None) -> list[_Part]:
    """The parts of the residuals D (T, N, 3) with their PCA bases: the `budget` shapes go to
    the parts' largest eigenvalues (the split that explains the most squared residual); a
    part with none is left out. `joints` restricts the parts to those joints."""
    cands: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for j in (range(len(membership)) if joints is None else joints):
        s = np.flatnonzero(membership[j] > 0)
        if not s.size:
            continue
        E = (membership[j, s][None, :, None] * D[:, s]).reshape(len(D), -1)
        # through the (T, T) Gram matrix: the captured frames are far fewer than 3 s
        w, U = np.linalg.eigh(E @ E.T)
        order = np.argsort(w)[::-1]
        cands.append((j, s, w[order], U[:, order], E))
    top = max((float(c[2][0]) for c in cands), default=0.0)
    pool = sorted(((float(v), i) for i, c in enumerate(cands) for v in c[2]
                   if v > 1e-12 * max(top, 1e-300)), reverse=True)[:budget]
    counts = np.bincount([i for _, i in pool], minlength=len(cands))
    parts = []
    for i, (j, s, w, U, E) in enumerate(cands):
        k = int(counts[i])
        if k:
            B = (U[:, :k].T @ E) / np.sqrt(w[:k])[:, None]
            parts.append(_Part(j, s, membership[j, s], masks[j], B))
    return parts


def _fit_part(c: _Candidate, fr: np.ndarray, C: np.ndarray, spacing: float,
              centre_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                               np.ndarray]:
    """One part's regressor of kind `c` fitted to its features `fr` (T, Fr) and coefficients
    C (T, k): linear `(Fr + 1, k)`, rbf `(M, k)` at the frames `centre_idx` (M,), scale (3,)
    (sigma, fade near, fade far) and bounds lo/hi `(k,)` (the captured range widened 10 %)."""
    T, k = C.shape
    lin = np.zeros((fr.shape[1] + 1, k))
    rest = C
    if c.kind in ("linear", "hybrid"):
        lin = _ridge(fr, C, c.lam)
        rest = C - np.concatenate([fr, np.ones((T, 1))], axis=1) @ lin
    sigma = c.sigma_scale * spacing
    rbf = (_rbf_weights(fr[centre_idx], fr, rest, sigma) if c.kind in ("rbf", "hybrid")
           else np.zeros((len(centre_idx), k)))
    span = C.max(axis=0) - C.min(axis=0)
    return (lin, rbf, np.array([sigma, FADE[0] * spacing, FADE[1] * spacing]),
            C.min(axis=0) - 0.1 * span, C.max(axis=0) + 0.1 * span)


def _centres(T: int) -> np.ndarray:
    """Frame indices `(M,)` of the RBF centres among T fitted frames."""
    return np.unique(np.linspace(0, T - 1, min(T, MAX_CENTRES)).round().astype(int))


LAMS = (1e-2, 1e-1, 1.0)
SIGMAS = (0.5, 1.0, 2.0, 4.0, 8.0)


def fit_corrective(
    skeleton: Skeleton, skin: SkinWeights, rest_vertices: np.ndarray, poses: Poses,
    frames: np.ndarray, *, groups: Sequence[int] | np.ndarray | None = None,
    components: int = 32, kind: str = "auto", structure: str = "auto",
    progress: Callable[[str, int, int], None] | None = None,
    report: dict[str, Any] | None = None,
) -> PoseCorrective | None:
    """Fit the corrective of a rig to its captured `frames` (T, N, 3) world vertices posed
    by `poses` (T frames). `groups` (T,) numbers the motion of each frame (frames of one
    motion consecutive); `components` bounds K; `kind` is one of `KINDS` (that regressor in
    every part) or "auto": every candidate is fitted without the tail of each motion and
    scored on it, part by part; "local" (each part its best, or nothing) and each single
    regressor for all parts compete, and the best is refitted on every frame. Returns None
    when skinning alone scores best. The scores (rest-space RMS in the rig's units) are in
    the result's `figures`, and in `report["validation_rms"]` when a `report` dict is given
    (also when None is returned)."""
    if kind not in (*KINDS, "auto"):
        raise InvalidValueError(f"corrective kind {kind!r} is not one of auto, "
                                f"{', '.join(KINDS)}")
    if not 1 <= components <= MAX_COMPONENTS:
        raise InvalidValueError(f"components must be 1..{MAX_COMPONENTS}, got {components}")
    if structure not in STRUCTURES:
        raise InvalidValueError(f"corrective structure {structure!r} is not one of "
                                f"{', '.join(STRUCTURES)}")
    T = poses.num_frames
    g = np.zeros(T, dtype=np.int64) if groups is None else np.asarray(groups, dtype=np.int64)
    if g.shape != (T,):
        raise InvalidValueError(f"groups must be ({T},), got {g.shape}")
    rest = np.asarray(rest_vertices, dtype=np.float64)
    D = unskin(np.asarray(frames), skeleton, skin, poses) - rest[None]  # (T, N, 3)
    N = D.shape[1]
    f = pose_features(poses)
    membership, masks = region_joints(skeleton, skin)
    held = _split(g, VALIDATION_FRACTION)
    train = ~held
    structures = ("local", "whole") if structure == "auto" else (structure,)
    whole = (np.ones((1, N)), np.ones((1, f.shape[1]), bool))  # one part, every feature
    Dh = D[held]
    scores: dict[str, float] = {"none": _rms(Dh.reshape(len(Dh), -1))}
    labels: dict[str, tuple[str, _Candidate]] = {}  # score key -> (structure, candidate)
    choice: dict[int, _Candidate | None] = {}  # joint -> its best (None: skinning alone)
    if held.any() and T >= 3:
        tr = np.flatnonzero(train)
        cidx = _centres(len(tr))
        total = len(structures) * (len(LAMS) + len(SIGMAS) + 1)
        done = 0
        for st in structures:
            memb, msk = (membership, masks) if st == "local" else whole
            parts = _parts(D[tr], memb, msk, max(1, min(components, len(tr))))
            fits = []
            for p in parts:
                Et = p.residual(D[tr])
                fits.append((Et @ p.B.T, p.residual(Dh), _spacing(f[tr][:, p.mask], g[tr])))
            best: dict[int, tuple[float, _Candidate | None, np.ndarray | None]] = {
                i: (float((x[1] ** 2).sum()), None, None) for i, x in enumerate(fits)}
            prefix = "" if st == "local" else "whole "

            def score(c: _Candidate, parts: list[_Part] = parts, fits: list[Any] = fits,
                      best: dict[int, Any] = best, prefix: str = prefix, st: str = st) -> float:
                acc = np.zeros_like(Dh)
                for i, (p, (C, Eh, sp)) in enumerate(zip(parts, fits, strict=True)):
                    lin, rbf, sc, lo, hi = _fit_part(c, f[tr][:, p.mask], C, sp, cidx)
                    pred = _part_coefficients(f[held][:, p.mask], f[tr][cidx][:, p.mask], lin,
                                              rbf, sc, lo, hi) @ p.B
                    err = float(((Eh - pred) ** 2).sum())
                    if err < best[i][0] * (1.0 if best[i][1] is not None else 1.0 - MARGIN):
                        best[i] = (err, c, pred)
                    acc[:, p.support] += pred.reshape(len(Dh), -1, 3)
                key = prefix + c.label
                scores[key] = _rms((Dh - acc).reshape(len(Dh), -1))
                labels[key] = (st, c)
                return scores[key]

            cands = [_Candidate("linear", lam=x) for x in LAMS]
            cands += [_Candidate("rbf", sigma_scale=x) for x in SIGMAS]
            for c in cands:
                score(c)
                done += 1
                if progress is not None:
                    progress("corrective", done, total)
            lin_best = min((c for c in cands if c.kind == "linear"),
                           key=lambda c: scores[prefix + c.label])
            rbf_best = min((c for c in cands if c.kind == "rbf"),
                           key=lambda c: scores[prefix + c.label])
            score(_Candidate("hybrid", lin_best.lam, rbf_best.sigma_scale))
            done += 1
            if progress is not None:
                progress("corrective", done, total)
            if st == "local":
                acc = np.zeros_like(Dh)
                for i, p in enumerate(parts):
                    choice[p.joint] = best[i][1]
                    pred = best[i][2]
                    if pred is not None:
                        acc[:, p.support] += pred.reshape(len(Dh), -1, 3)
                scores["local"] = _rms((Dh - acc).reshape(len(Dh), -1))
    if report is not None:
        report["validation_rms"] = {a: round(b, 8) for a, b in scores.items()}
        report["validation_frames"] = int(held.sum())
    allowed = [k for k in scores if k != "none" and (
        kind == "auto" or (k in labels and labels[k][1].kind == kind))]
    chosen = min(allowed, key=lambda k: scores[k]) if allowed else None
    if kind == "auto" and (chosen is None or scores[chosen] >= scores["none"]):
        return None  # skinning alone measured best: no corrective
    if chosen is None:  # too few frames to hold any out: the forced kind, middling settings
        chosen = _Candidate(kind, 1e-1, 1.0).label
        labels[chosen] = (structures[0], _Candidate(kind, 1e-1, 1.0))
    st = "local" if chosen == "local" else labels[chosen][0]
    joints = [j for j, c in choice.items() if c is not None] if chosen == "local" else None
    memb, msk = (membership, masks) if st == "local" else whole
    parts = _parts(D, memb, msk, max(1, min(components, T)), joints)
    cidx = _centres(T)
    F, M = f.shape[1], len(cidx)
    K = max(1, sum(len(p.B) for p in parts))
    basis = np.zeros((K, N, 3), np.float32)
    lin_w, rbf_w = np.zeros((F + 1, K)), np.zeros((M, K))
    lo, hi = np.zeros(K), np.zeros(K)
    region = np.zeros(K, np.int64)
    part_masks, scales, used = [], [], {}
    k0 = 0
    for r, p in enumerate(parts):
        pc = choice[p.joint] if chosen == "local" else labels[chosen][1]
        assert pc is not None
        k = len(p.B)
        cols = slice(k0, k0 + k)
        C = p.residual(D) @ p.B.T
        lin, rbf, sc, lo[cols], hi[cols] = _fit_part(pc, f[:, p.mask], C,
                                                      _spacing(f[:, p.mask], g), cidx)
        basis[cols, p.support] = p.B.reshape(k, -1, 3)
        lin_w[np.append(np.flatnonzero(p.mask), F), cols] = lin
        rbf_w[:, cols] = rbf
        region[cols] = r
        part_masks.append(p.mask)
        scales.append(sc)
        used[skeleton.names[p.joint] if st == "local" else "whole"] = pc.label
        k0 += k
    if not parts:  # no residual at all (a forced kind): one zero shape
        part_masks, scales = [np.ones(F, bool)], [np.ones(3)]
    sp = _spacing(f, g)
    pick = None if chosen == "local" else labels[chosen][1]
    kind_fitted = "local" if pick is None else pick.kind
    figures: dict[str, Any] = {
        "chosen": kind_fitted, "structure": st,
        "lam": None if pick is None else pick.lam,
        "sigma_scale": None if pick is None else pick.sigma_scale,
        "components": K, "validation_frames": int(held.sum()),
        "validation_rms": {a: round(b, 8) for a, b in scores.items()},
        "parts": used,
        "explained_rms": _rms((D - _reconstruct(parts, D)).reshape(T, -1)),
        "skinning_rms": _rms(D.reshape(T, -1)),
    }
    return PoseCorrective(basis, kind_fitted, f[cidx], rbf_w, lin_w,
                          (1.0 if pick is None else pick.sigma_scale) * sp, FADE[0] * sp,
                          FADE[1] * sp,
                          lo, hi, figures, region, np.stack(part_masks), np.stack(scales))


def _reconstruct(parts: list[_Part], D: np.ndarray) -> np.ndarray:
    """The residuals D (T, N, 3) as the parts' bases explain them, `(T, N, 3)`."""
    out = np.zeros_like(D)
    for p in parts:
        E = p.residual(D)
        out[:, p.support] += ((E @ p.B.T) @ p.B).reshape(len(D), -1, 3)
    return out
