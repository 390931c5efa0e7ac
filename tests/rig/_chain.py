"""A small synthetic rigged creature for the rig tests: a tube of three segments (a root and
two hinged joints), its true skin weights, and captured frames that carry a non-rigid bulge
the skinning cannot explain (a function of the bend, like a muscle), so a corrective has
something real to learn. Built from first principles, no fitter involved."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dynsurf.rig.skeleton import Poses, Skeleton, SkinWeights, forward_kinematics, skin_vertices


@dataclass
class Chain:
    skeleton: Skeleton
    skin: SkinWeights
    rest: np.ndarray  # (N, 3)
    faces: np.ndarray  # (F, 3)


def tube(rings: int = 12, points: int = 8, length: float = 1.2, radius: float = 0.1
         ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (rings*points, 3) of a tube along +Y from y=0 to `length`, and its faces."""
    y = np.linspace(0.0, length, rings)
    a = np.linspace(0, 2 * np.pi, points, endpoint=False)
    v = np.stack([np.repeat(radius * np.cos(a)[None], rings, 0),
                  np.repeat(y[:, None], points, 1),
                  np.repeat(radius * np.sin(a)[None], rings, 0)], -1).reshape(-1, 3)
    f = []
    for r in range(rings - 1):
        for p in range(points):
            i, j = r * points + p, r * points + (p + 1) % points
            f += [[i, j, i + points], [j, j + points, i + points]]
    return v.astype(np.float32), np.asarray(f, np.int32)


def chain() -> Chain:
    """Three joints at y = 0, 0.4, 0.8 (root, knee, ankle); each vertex blends the two joints
    nearest its height."""
    rest, faces = tube()
    skel = Skeleton(("root", "mid", "tip"), np.array([-1, 0, 1]),
                    np.array([[0.0, 0.0, 0.0], [0.0, 0.4, 0.0], [0.0, 0.4, 0.0]]), ("", "", ""))
    y = rest[:, 1].astype(np.float64)
    joints_y = np.array([0.0, 0.4, 0.8])
    # linear blend between consecutive joints over +-0.1 around each joint
    idx = np.zeros((len(y), 2), np.int32)
    w = np.zeros((len(y), 2), np.float32)
    for i, yy in enumerate(y):
        seg = 0 if yy < 0.4 else (1 if yy < 0.8 else 2)
        idx[i] = [seg, min(seg + 1, 2)] if seg < 2 else [2, 1]
        w[i] = [1.0, 0.0]
        for k in (1, 2):
            d = yy - joints_y[k]
            if abs(d) < 0.1:
                t = (d + 0.1) / 0.2  # 0 below, 1 above
                idx[i] = [k - 1, k]
                w[i] = [1.0 - t, t]
    return Chain(skel, SkinWeights(idx, w), rest, faces)


def poses(frames: int, *, seed: int = 0, scale: float = 1.0, phase: float = 0.0) -> Poses:
    """`frames` poses bending both joints about Z (smoothly, like a motion), the root
    turning about Y and walking along X."""
    t = np.linspace(0, 2 * np.pi, frames) + phase
    rng = np.random.default_rng(seed)
    a1 = scale * (0.6 * np.sin(t) + 0.05 * rng.standard_normal(frames))
    a2 = scale * (0.8 * np.sin(2 * t + 0.3))
    rot = np.zeros((frames, 3, 4))
    rot[:, 0] = Rotation.from_euler("y", (0.3 * t)[:, None]).as_quat()
    rot[:, 1] = Rotation.from_euler("z", a1[:, None]).as_quat()
    rot[:, 2] = Rotation.from_euler("z", a2[:, None]).as_quat()
    root = np.stack([0.1 * t, np.zeros(frames), np.zeros(frames)], 1)
    return Poses(rot, root)


def captured(c: Chain, p: Poses) -> np.ndarray:
    """The 'captured' surface (T, N, 3): the skinning of the rest tube plus, in rest space,
    a bulge around each bent joint that grows with the bend (|angle|), non-linear in pose."""
    ang = np.abs(Rotation.from_quat(p.rotations[:, 1:].reshape(-1, 4)).magnitude()
                 ).reshape(p.num_frames, 2)
    y = c.rest[:, 1].astype(np.float64)
    radial = c.rest.astype(np.float64).copy()
    radial[:, 1] = 0.0
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    out = []
    g, q = forward_kinematics(c.skeleton, p)
    for t in range(p.num_frames):
        bulge = sum(0.04 * ang[t, k] ** 2 * np.exp(-((y - jy) / 0.08) ** 2)
                    for k, jy in enumerate((0.4, 0.8)))
        shaped = c.rest + (bulge[:, None] * radial)
        out.append(skin_vertices(shaped, c.skin, c.skeleton.rest_positions(),
                                 g[t:t + 1], q[t:t + 1])[0])
    return np.stack(out)


def model_rig(model_path: Path, *, corrective: bool = True):  # -> Rig
    """A rig for the tiny synthetic model of tests/_artifacts.py (a rippling grid, motions
    walk and run), assembled through `assemble_rig` exactly as `fit_rig` does, with an
    honest hand-made skeleton in place of the fitter: two joints, the child's rotation about
    Z following the ripple's phase, every vertex skinned to the root. Its skinning is the
    flat grid; the corrective learns the ripple from the pose."""
    from dynsurf.identity import model_content_hash
    from dynsurf.model.store import load_model
    from dynsurf.rig.build import assemble_rig, model_frames

    model = load_model(model_path)
    frames, counts = model_frames(model)
    rest = frames[0].copy()
    rest[:, 2] = 0.0
    skel = Skeleton(("root", "tip"), np.array([-1, 0]),
                    np.array([[0.25, 0.25, 0.0], [0.1, 0.0, 0.0]]), ("", ""))
    skin = SkinWeights(np.zeros((len(rest), 1), np.int32), np.ones((len(rest), 1), np.float32))
    phase = []
    for n, c in zip(model.motion_names, counts, strict=True):
        freq = {"walk": 1.0, "run": 2.0}[n]
        phase.append(2 * np.pi * freq * np.arange(c) / 30.0)
    ph = np.concatenate(phase)
    rot = np.zeros((len(ph), 2, 4))
    rot[:, 0, 3] = 1.0
    rot[:, 1] = Rotation.from_rotvec(np.stack([np.zeros_like(ph), 0.3 * np.sin(ph),
                                               0.3 * np.cos(ph)], 1)).as_quat()
    poses_ = Poses(rot, np.repeat(skel.offsets[:1], len(ph), 0))
    meta = {"fps": model.fps, "up_axis": model.up_axis, "units": model.units,
            "topology_hash": model.topology_hash,
            "source": {"kind": "model", "path": str(model.path),
                       "content_hash": model_content_hash(model.path)},
            "figures": {"joints": 2}}
    return assemble_rig(skel, skin, rest, poses_, frames, model.motion_names, counts, meta,
                        corrective=corrective, components=4)
