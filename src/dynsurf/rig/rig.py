"""The Rig: a character's skeleton, its skin, its captured motions as poses, and the
pose-conditioned corrective that puts the captured surface detail back on top of the
skinning. Pose to surface is `Rig.pose_surface`, the one function the Player, the viewer,
`dynsurf drive` and the rigged glTF agree on.

The corrective is applied in rest (bind) space, before skinning, as SMPL's pose blend shapes
and glTF's morph targets are: `v = LBS(rest + sum_k c_k(pose) basis_k)`. So a rigged glTF
carries the basis as morph targets and `coefficients` as their per-frame weights, exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, TypedDict

import numpy as np

from dynsurf.errors import FormatError
from dynsurf.manifest import JsonObject
from dynsurf.rig.skeleton import Poses, Skeleton, SkinWeights, forward_kinematics, skin_vertices


class Corrective(Protocol):
    """A pose-space corrective: `basis` (K, N, 3) float32 rest-space blend shapes, and the
    per-frame weights of each for a motion (`coefficients(poses) -> (T, K)` float32)."""

    @property
    def basis(self) -> np.ndarray:
        """Rest-space blend shapes `(K, N, 3)` float32."""
        ...

    def coefficients(self, poses: Poses) -> np.ndarray:
        """Each blend shape's weight in every frame of `poses`: `(T, K)` float32."""
        ...


class RigFields(TypedDict, total=False):
    """The rig.json fields a Rig carries beside its arrays (rig/store.py's SCHEMA checks them
    on open; a rig built in memory has what its builder gave it)."""

    fps: float
    up_axis: str
    units: str
    topology_hash: str
    #: what it was fitted from: kind, path, content_hash, skeleton, seed, ...
    source: JsonObject
    #: fit figures: joints, skinning and pose-to-surface errors (% of the diagonal), corrective
    figures: JsonObject


@dataclass(frozen=True, eq=False)
class Rig:
    """`skeleton`, `skin` (N vertices), `rest_vertices` (N, 3) float32 bind-pose surface,
    `motions`: captured motion name -> its `Poses` (one per captured frame, world axes of the
    dataset, root included), `corrective` (or None: skinning alone), `meta`: the manifest's
    descriptive fields (fps, up_axis, units, topology_hash, fit figures)."""

    skeleton: Skeleton
    skin: SkinWeights
    rest_vertices: np.ndarray
    motions: dict[str, Poses]
    corrective: Corrective | None = None
    meta: RigFields = field(default_factory=lambda: RigFields())

    def __post_init__(self) -> None:
        r = np.asarray(self.rest_vertices, dtype=np.float32)
        if r.ndim != 2 or r.shape[1] != 3 or not np.isfinite(r).all():
            raise FormatError(f"rest vertices must be finite (N, 3), got {r.shape}")
        if self.skin.num_vertices != r.shape[0]:
            raise FormatError(f"skin has {self.skin.num_vertices} vertices, the rest surface "
                              f"{r.shape[0]}")
        self.skin.check_joints(self.skeleton.num_joints)
        for name, p in self.motions.items():
            if p.num_joints != self.skeleton.num_joints:
                raise FormatError(f"motion {name!r} has {p.num_joints} joints, the skeleton "
                                  f"{self.skeleton.num_joints}")
        if self.corrective is not None:
            b = self.corrective.basis
            if b.ndim != 3 or b.shape[1:] != r.shape:
                raise FormatError(f"corrective basis must be (K, {r.shape[0]}, 3), got {b.shape}")
        object.__setattr__(self, "rest_vertices", r)

    @property
    def num_vertices(self) -> int:
        return int(self.rest_vertices.shape[0])

    def skinning(self, poses: Poses) -> np.ndarray:
        """The skinning alone, no corrective: world vertices `(T, N, 3)` float32."""
        g, p = forward_kinematics(self.skeleton, poses)
        return skin_vertices(self.rest_vertices, self.skin, self.skeleton.rest_positions(), g, p)

    def pose_surface(self, poses: Poses, *, chunk: int = 32) -> np.ndarray:
        """The character's surface for `poses`: world vertices `(T, N, 3)` float32, skinning
        of the rest surface plus the corrective's blend shapes. Vectorised over frames,
        `chunk` at a time (memory bounded by chunk x N x 3 floats), joint by joint: each
        joint moves the shaped rest of the vertices it weighs by one batched 3 x 3 product."""
        if self.corrective is None:
            return self.skinning(poses)
        c = np.asarray(self.corrective.coefficients(poses), dtype=np.float32)  # (T, K)
        basis = self.corrective.basis.reshape(len(self.corrective.basis), -1)  # (K, 3N)
        g, q = forward_kinematics(self.skeleton, poses)
        rest_joints = self.skeleton.rest_positions()
        N, J = self.num_vertices, self.skeleton.num_joints
        dense = np.zeros((N, J))
        np.add.at(dense, (np.arange(N)[:, None], self.skin.index),
                  self.skin.weight.astype(np.float64))
        members = [(j, v, dense[v, j][None, :, None])
                   for j, v in ((j, np.flatnonzero(dense[:, j] > 0)) for j in range(J))
                   if v.size]
        out = np.empty((poses.num_frames, N, 3), dtype=np.float32)
        step = max(1, chunk)
        for t0 in range(0, poses.num_frames, step):
            t1 = min(t0 + step, poses.num_frames)
            shaped = (self.rest_vertices[None] + (c[t0:t1] @ basis).reshape(t1 - t0, N, 3)
                      ).astype(np.float64)
            acc = np.zeros((t1 - t0, N, 3))
            for j, v, w in members:
                x = shaped[:, v] - rest_joints[j]  # (t, s, 3)
                R = g[t0:t1, j][:, None]  # (t, 1, 3, 3)
                moved = (x[..., 0:1] * R[..., 0] + x[..., 1:2] * R[..., 1]
                         + x[..., 2:3] * R[..., 2])  # R x, column by column
                acc[:, v] += w * (moved + q[t0:t1, j][:, None])
            out[t0:t1] = acc
        return out
