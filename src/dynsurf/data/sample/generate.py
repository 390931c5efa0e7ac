"""Build the sample dataset: anny bodies performing pybullet's humanoid mocap clips."""

from __future__ import annotations

import importlib.metadata
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf.atomic import prepare_output
from dynsurf.data.dataset import KIND as DATASET_KIND
from dynsurf.data.dataset import Dataset
from dynsurf.data.sample import body as body_mod
from dynsurf.data.sample import truth
from dynsurf.data.sample.bodies import sample_phenotypes
from dynsurf.data.sample.clips import Motion, load_motion, resolve_clip_names
from dynsurf.data.sample.retarget import (
    Retarget,
    bone_deltas,
    build_retarget,
    pelvis_trajectory,
    root_head_positions,
)
from dynsurf.data.sample.skeleton import Skeleton, forward_kinematics, load_skeleton
from dynsurf.errors import InputError
from dynsurf.values import CAPTURE_FPS

AXES = "Y up, metres, facing +X, character's right at +Z (the mocap's axes); floor at y=0"


@dataclass
class PosedClip:
    vertices: np.ndarray  # (T, N, 3) world (captured) coordinates
    pelvis: np.ndarray  # (T, 3) hip-centre trajectory
    joints: np.ndarray  # (T, B, 3) posed anny bone heads
    floor_lift: np.ndarray  # (T,) metres the body was raised to stay above the floor
    true_rotations: np.ndarray  # (T, J, 4) the true skeleton's local quaternions (truth.py)


def floor_lift(lowest: np.ndarray, *, cyclic: bool) -> np.ndarray:
    """Per-frame lift `(T,)` that keeps the lowest vertex (`lowest` `(T,)`, height of each
    frame's lowest vertex above the floor) out of the floor, eased in and out over a
    few frames so that it does not pop. The mocap's crude foot boxes dip up to ~7 cm into
    its floor at toe-off, and anny's soft body is thicker than the mocap's collision shapes
    where hands, knees or back touch the ground. Frames more than a few frames away from
    any penetration are untouched."""
    from scipy.ndimage import gaussian_filter1d, maximum_filter1d

    raw = np.maximum(0.0, -lowest)
    if not raw.any():
        return raw
    mode = "wrap" if cyclic else "nearest"
    smooth = gaussian_filter1d(maximum_filter1d(raw, size=5, mode=mode), sigma=1.5, mode=mode)
    return np.maximum(raw, smooth)


def pose_clip(
    model: Any, body: body_mod.RestBody, rt: Retarget, skel: Skeleton, motion: Motion
) -> PosedClip:
    """Retarget one resampled clip onto one body, kept above the floor (y = 0)."""
    g, _ = forward_kinematics(skel, motion)
    deltas = bone_deltas(rt, g)
    pelvis = pelvis_trajectory(rt, motion.root_pos)
    root_head = root_head_positions(rt, pelvis, deltas[:, 0])
    verts, joints = body_mod.pose_vertices(model, body, deltas, root_head)
    lift = floor_lift(verts[..., 1].min(axis=1), cyclic=motion.loop == "wrap")
    verts[..., 1] += lift[:, None]
    joints[..., 1] += lift[:, None]
    pelvis = pelvis.copy()
    pelvis[:, 1] += lift
    return PosedClip(verts, pelvis, joints, lift, truth.local_rotations(skel, rt, g))


def _version(pkg: str) -> str:
    try:
        return importlib.metadata.version(pkg)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _source_label(path: str) -> str:
    """Clip path relative to the pybullet_data package (machine independent)."""
    p = Path(path)
    return "pybullet_data/" + "/".join(p.parts[-3:])


def build_sample(
    out: str | Path,
    *,
    clips: str | list[str] = "walk,run,jump,dance_a",
    resolution: str = "low",
    bodies: int = 1,
    fps: float = 30.0,
    seed: int = 0,
    overwrite: bool = False,
    name: str | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> Path:
    """Write the sample dataset to `out` atomically and return its path.

    One motion per (body, clip): ``walk`` for one body, ``b1-walk``, ``b2-walk``... for
    several. Vertices are stored relative to the pelvis (translation only) and the pelvis
    trajectory is the motion's root. `progress(done, total, name)` is called before each
    motion is made and once more at the end (name "")."""
    out = Path(out)
    names = resolve_clip_names(clips)
    if bodies < 1:
        raise InputError(f"body count must be at least 1, got {bodies}")
    fps = CAPTURE_FPS.check(fps, "fps")
    prepare_output(out, overwrite=overwrite, kind=DATASET_KIND)
    model = body_mod.load_model(resolution)
    skel = load_skeleton()
    phenotypes = sample_phenotypes(model, bodies, seed)
    motions = {n: load_motion(n, fps) for n in names}
    rests = [body_mod.rest_body(model, ph) for ph in phenotypes]
    faces = rests[0].faces
    body_info = [
        {"name": f"b{i + 1}", "phenotype": ph, "height_m": float(np.ptp(r.vertices[:, 1]))}
        for i, (ph, r) in enumerate(zip(phenotypes, rests, strict=True))
    ]
    extra = {
        "generator": "dynsurf sample",
        "axes": AXES,
        "resolution": resolution,
        "anny_topology": body_mod.TOPOLOGIES[resolution],
        "anny_version": _version("anny"),
        "pybullet_version": _version("pybullet"),
        "clips": names,
        "bodies": body_info,
        "seed": int(seed),
        "true_skeleton": {
            "names": list(skel.joints),
            "parents": [int(p) for p in skel.parents],
            "labels": [truth.JOINT_LABELS[n] for n in skel.joints],
            "files": [truth.ROTATIONS_FILE, truth.JOINTS_FILE],
            "about": "the DeepMimic humanoid as it drives the body, rest pose = the body's "
                     "rest pose, root = root.npy (docs/rig.md)",
        },
        "licences": {
            "body": "anny (Apache-2.0), MakeHuman assets via MPFB2 (CC0-1.0)",
            "motion": "pybullet_data humanoid clips (zlib licence, DeepMimic data)",
        },
    }
    with Dataset.build(
        out,
        faces,
        rests[0].vertices.shape[0],
        name=name or out.name,
        fps=fps,
        units="m",
        up_axis="y",
        overwrite=overwrite,
        extra=extra,
    ) as ds:
        total, done = len(rests) * len(names), 0
        for bi, rest in enumerate(rests):
            rt = build_retarget(skel, rest)
            for clip in names:
                seq = clip if bodies == 1 else f"b{bi + 1}-{clip}"
                if progress:
                    progress(done, total, seq)
                done += 1
                m = motions[clip]
                posed = pose_clip(model, rest, rt, skel, m)
                centred = posed.vertices - posed.pelvis[:, None, :]
                offsets = truth.rest_offsets(skel, rest)
                ds.append_motion(
                    seq,
                    centred.astype(np.float32),
                    posed.pelvis.astype(np.float32),
                    source=_source_label(m.source),
                    centred=True,
                    root_mode="pelvis",
                    extra={
                        "clip": clip,
                        "clip_file": _source_label(m.source),
                        "loop": m.loop,
                        "source_fps": round(m.source_fps, 3),
                        "loop_correction_deg": round(m.loop_correction_deg, 2),
                        **({"turn_deg_s": m.turn_deg_s, "lean_deg": round(m.lean_deg, 2)}
                           if m.turn_deg_s else {}),
                        "body": body_info[bi]["name"],
                        "phenotype": rest.phenotype,
                        "leg_scale": round(rt.scale, 4),
                        "floor_lift_max_m": round(float(posed.floor_lift.max()), 4),
                        "floor_lift_mean_m": round(float(posed.floor_lift.mean()), 4),
                        "true_offsets": offsets.round(6).tolist(),
                    },
                )
                seq_dir = ds.path / "sequences" / seq
                np.save(seq_dir / truth.ROTATIONS_FILE, posed.true_rotations.astype(np.float32))
                np.save(seq_dir / truth.JOINTS_FILE, truth.joint_positions(
                    skel, offsets, posed.true_rotations, posed.pelvis).astype(np.float32))
        if progress:
            progress(done, total, "")
    return out
