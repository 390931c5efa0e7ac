"""`fit_rig`: a trained model's captured motions -> its Rig (the library call behind
`dynsurf rig`). Every motion is decoded by the model's codec (world = decoded + root), the
skeleton is fitted to all of them at once (`dynsurf.rig.fit.fit_skeleton`: one skeleton,
one skin, one rest surface for the whole character), labelled as a humanoid where its tree
is one (`dynsurf.rig.labels`, inside the fit), the per-frame poses are split back per
motion, and the corrective is fitted to the captured frames (`dynsurf.rig.corrective`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from dynsurf.codec.base import decode_chunked
from dynsurf.data.dataset import Dataset
from dynsurf.errors import InputError, InvalidValueError
from dynsurf.identity import model_content_hash
from dynsurf.manifest import JsonObject
from dynsurf.metrics import bbox_diagonal, pct, vertex_errors
from dynsurf.model.store import Model
from dynsurf.rig.corrective import fit_corrective
from dynsurf.rig.rig import Rig, RigFields
from dynsurf.rig.skeleton import Poses, Skeleton, SkinWeights

ProgressFn = Callable[[str, int, int], None]


def model_frames(model: Model, motions: Sequence[str] | None = None
                 ) -> tuple[np.ndarray, list[int]]:
    """World vertices of every captured frame of `motions` (default all, model order),
    concatenated: `(T, N, 3)` float32 (decoded + root), and each motion's frame count."""
    names = list(model.motion_names) if motions is None else list(motions)
    out, counts = [], []
    for n in names:
        v = decode_chunked(model.codec, model.latents[n]).astype(np.float32)
        out.append(v + model.roots[n][:, None, :].astype(np.float32))
        counts.append(len(v))
    return np.concatenate(out, axis=0), counts


def split_poses(poses: Poses, names: Sequence[str], counts: Sequence[int]) -> dict[str, Poses]:
    """Poses over all frames, concatenated in `names` order -> motion name -> its Poses."""
    if sum(counts) != poses.num_frames:
        raise InvalidValueError(f"{poses.num_frames} poses for {sum(counts)} frames")
    out, o = {}, 0
    for n, c in zip(names, counts, strict=True):
        out[n] = poses.slice(o, o + c)
        o += c
    return out


def assemble_rig(
    skeleton: Skeleton, skin: SkinWeights, rest_vertices: np.ndarray, poses: Poses,
    frames: np.ndarray, names: Sequence[str], counts: Sequence[int], meta: RigFields,
    *, corrective: bool = True, components: int = 32, corrective_kind: str = "auto",
    progress: ProgressFn | None = None,
) -> Rig:
    """The Rig of a skeleton fitted to `frames` (T, N, 3) world vertices, `poses` over those
    T frames (motions `names` of `counts` frames, concatenated): poses split per motion, the
    corrective fitted (unless `corrective` is False), the skinning and pose-to-surface errors
    on the captured frames added to `meta["figures"]` in % of the bbox diagonal."""
    groups = np.repeat(np.arange(len(counts)), counts)
    cor = None
    report: dict[str, Any] = {}
    if corrective:
        cor = fit_corrective(skeleton, skin, rest_vertices, poses, frames, groups=groups,
                             components=components, kind=corrective_kind, progress=progress,
                             report=report)
    rig = Rig(skeleton, skin, rest_vertices, split_poses(poses, names, counts), cor,
              meta.copy())
    diag = bbox_diagonal(frames)
    figs: JsonObject = dict(meta.get("figures", {}))
    sk = vertex_errors(frames, rig.skinning(poses))
    figs["skinning_mean_pct"] = pct(float(sk.mean()), diag)
    figs["skinning_max_pct"] = pct(float(sk.max()), diag)
    if cor is not None:
        ps = vertex_errors(frames, rig.pose_surface(poses))
        figs["pose_surface_mean_pct"] = pct(float(ps.mean()), diag)
        figs["pose_surface_max_pct"] = pct(float(ps.max()), diag)
    figs["corrective"] = None if cor is None else cor.kind
    # the candidates' scores on the captured frames held out of the corrective's own fit
    # (also when skinning alone scored best and no corrective was kept)
    figs["corrective_validation_rms"] = report.get("validation_rms")
    rig.meta["figures"] = figs
    return rig


def true_skeleton_rig(model: Model, dataset: Dataset, *,
                      joint_map: Mapping[str, str] | None = None, corrective: bool = True,
                      components: int = 32, progress: ProgressFn | None = None) -> Rig:
    """The Rig of `model` on the skeleton its `dataset` carries (the sample's true DeepMimic
    skeleton, `dynsurf.rig.truth.true_skeleton`) instead of a fitted one: its poses of every
    captured frame, skin weights and rest surface fitted to the model's decoded frames for
    that skeleton (`dynsurf.rig.fit.skin_for_skeleton`), then the corrective. InputError
    when the dataset carries no skeleton or is not the model's."""
    from dynsurf.rig.fit import skin_for_skeleton  # rigfit's part (docs/rig.md "Fitting")
    from dynsurf.rig.labels import apply_joint_map
    from dynsurf.rig.truth import true_skeleton

    model.check_dataset(dataset)
    found = true_skeleton(dataset)
    if found is None:
        raise InputError("this dataset carries no skeleton (only a one-body `dynsurf sample` "
                         "does): use the fitted skeleton", path=dataset.path)
    skeleton, by_motion = found
    names = list(model.motion_names)
    frames, counts = model_frames(model)
    if [by_motion[n].num_frames if n in by_motion else None for n in names] != counts:
        raise InputError(f"the dataset's motions and frames differ from model {model.path}'s",
                         path=dataset.path)
    poses = Poses(np.concatenate([by_motion[n].rotations for n in names]),
                  np.concatenate([by_motion[n].root for n in names]))
    if progress is not None:
        progress("skin weights for the dataset's skeleton", 0, 1)
    skin, rest = skin_for_skeleton(frames, skeleton, poses)
    if joint_map:
        skeleton = apply_joint_map(skeleton, dict(joint_map))
    meta = _meta(model, {"skeleton": "true", "dataset": str(dataset.path.resolve())})
    meta["figures"] = {"joints": skeleton.num_joints}
    return assemble_rig(skeleton, skin, rest, poses, frames, names, counts, meta,
                        corrective=corrective, components=components, progress=progress)


def _meta(model: Model, source: JsonObject) -> RigFields:
    """The rig.json fields that come from the model (fps, axes, units, topology, source)."""
    return {
        "fps": float(model.fps), "up_axis": model.up_axis, "units": model.units,
        "topology_hash": model.topology_hash,
        "source": {"kind": "model", "path": str(model.path.resolve()),
                   "content_hash": model_content_hash(model.path), **source},
    }


def fit_rig(model: Model, *, joints: int | None = None,
            joint_map: Mapping[str, str] | None = None, seed: int = 0,
            corrective: bool = True, components: int = 32,
            progress: ProgressFn | None = None) -> Rig:
    """The Rig of a trained `model`, fitted from its captured geometry alone: skeleton with
    at most `joints` joints (None: chosen by error), humanoid labels from the tree's shape
    (`joint_map`, joint name -> label, overrides them), poses per motion, corrective.
    `progress(stage, done, total)` hears each stage."""
    from dynsurf.rig.fit import fit_skeleton  # rigfit's part (docs/rig.md "Fitting")
    from dynsurf.rig.labels import apply_joint_map

    names = list(model.motion_names)
    frames, counts = model_frames(model)

    def fit_progress(done: int, total: int, stage: str) -> None:  # fit.py's argument order
        if progress is not None:
            progress(stage, done, total)

    # the fit labels a humanoid tree itself (from its shape, rest pose and travel direction)
    fit = fit_skeleton(frames, model.faces, max_joints=joints, seed=seed,
                       progress=fit_progress, up_axis=model.up_axis)
    skeleton = fit.skeleton
    if joint_map:
        skeleton = apply_joint_map(skeleton, dict(joint_map))
    meta = _meta(model, {"seed": int(seed), "max_joints": joints, "skeleton": "fitted"})
    meta["figures"] = dict(fit.figures)
    return assemble_rig(skeleton, fit.skin, fit.rest_vertices, fit.poses, frames, names,
                        counts, meta, corrective=corrective, components=components,
                        progress=progress)
