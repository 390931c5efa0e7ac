"""The sample's true skeleton (stored by `dynsurf sample`) and a skeleton fitted to the
sample from geometry alone, compared with it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dynsurf.data.dataset import Dataset
from dynsurf.metrics import bbox_diagonal
from dynsurf.rig.compare import match_joints
from dynsurf.rig.fit import fit_skeleton, skin_for_skeleton
from dynsurf.rig.skeleton import Poses, forward_kinematics, skin_vertices
from dynsurf.rig.truth import true_joint_positions, true_skeleton

PIVOTS = ("chest", "right_hip", "right_knee", "right_ankle", "right_shoulder", "right_elbow",
          "left_hip", "left_knee", "left_ankle", "left_shoulder", "left_elbow")


def _world(ds: Dataset, step: int = 1) -> tuple[np.ndarray, dict[str, slice]]:
    frames, spans, o = [], {}, 0
    for n in ds.motion_names:
        m = ds.motion(n)
        w = (np.asarray(m.vertices) + m.root[:, None])[::step]
        frames.append(w)
        spans[n] = slice(o, o + len(w))
        o += len(w)
    return np.concatenate(frames).astype(np.float32), spans


def _cat(poses: dict[str, Poses], names: list[str], step: int = 1) -> Poses:
    return Poses(np.concatenate([poses[n].rotations[::step] for n in names]),
                 np.concatenate([poses[n].root[::step] for n in names]))


@pytest.mark.slow
def test_true_skeleton_round_trip(low_res_sample: Path) -> None:
    ds = Dataset.open(low_res_sample)
    got = true_skeleton(ds)
    assert got is not None
    skel, poses = got
    assert skel.num_joints == 15 and skel.labels[0] == "hips"
    assert set(poses) == set(ds.motion_names)
    for n in ds.motion_names:
        assert poses[n].num_frames == ds.motion_meta(n).frames
        np.testing.assert_allclose(poses[n].root, ds.motion(n).root, atol=1e-6)
        _, p = forward_kinematics(skel, poses[n])
        stored = true_joint_positions(ds, n)
        assert stored is not None
        np.testing.assert_allclose(p, stored, atol=1e-4)
    # the true skeleton explains the surface: its skinning reproduces the frames
    v, _ = _world(ds)
    allp = _cat(poses, ds.motion_names)
    skin, rest = skin_for_skeleton(v, skel, allp)
    g, p = forward_kinematics(skel, allp)
    e = np.linalg.norm(skin_vertices(rest, skin, skel.rest_positions(), g, p) - v, axis=2)
    assert 100 * np.sqrt((e ** 2).mean()) / bbox_diagonal(v) < 0.2


def test_datasets_without_truth_load_and_say_none(low_res_sample: Path, tmp_path: Path
                                                  ) -> None:
    src = Dataset.open(low_res_sample)
    m = src.motion("walk")
    with Dataset.build(tmp_path / "plain", src.faces, src.num_vertices) as ds:
        ds.append_motion("walk", np.asarray(m.vertices), np.asarray(m.root))
    assert true_skeleton(Dataset.open(tmp_path / "plain")) is None
    assert true_joint_positions(Dataset.open(tmp_path / "plain"), "walk") is None


@pytest.mark.slow
def test_a_motion_added_later_is_left_out(low_res_sample: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "sample"
    shutil.copytree(low_res_sample, copy)
    m = Dataset.open(copy).motion("walk")
    with Dataset.extend(copy) as ds:
        ds.append_motion("driven", np.asarray(m.vertices)[:5], np.asarray(m.root)[:5])
    got = true_skeleton(Dataset.open(copy))
    assert got is not None
    assert "driven" not in got[1] and "walk" in got[1]


def test_a_corrupt_truth_file_is_a_format_error(low_res_sample: Path, tmp_path: Path
                                               ) -> None:
    import shutil

    from dynsurf.errors import FormatError

    copy = tmp_path / "sample"
    shutil.copytree(low_res_sample, copy)
    np.save(copy / "sequences" / "run" / "true_rotations.npy", np.zeros((3, 15, 4), np.float32))
    with pytest.raises(FormatError, match="run/true_rotations.npy"):
        true_skeleton(Dataset.open(copy))


@pytest.mark.slow
def test_fitted_sample_is_a_labelled_humanoid_near_the_truth(low_res_sample: Path) -> None:
    ds = Dataset.open(low_res_sample)
    got = true_skeleton(ds)
    assert got is not None
    skel, poses = got
    v, _ = _world(ds, step=2)
    fit = fit_skeleton(v, ds.faces)
    assert fit.figures["humanoid"]
    assert fit.figures["rms_error_pct"] < 0.5
    labels = fit.skeleton.labelled()
    for lab in ("hips", "chest", "head", "left_upper_leg", "right_upper_leg",
                "left_lower_arm", "right_lower_arm"):
        assert lab in labels
    _, fitted = forward_kinematics(fit.skeleton, fit.poses)
    _, true = forward_kinematics(skel, _cat(poses, ds.motion_names, step=2))
    sel = [skel.index(n) for n in PIVOTS]
    match, dist = match_joints(fitted, true, sel)
    assert dist.max() < 0.06, dict(zip(PIVOTS, dist.round(3), strict=True))  # metres
    # the joint matched to each true limb joint carries that limb's label, on the right side
    for name, j in zip(PIVOTS[1:], match[1:], strict=True):
        assert fit.skeleton.labels[j] == skel.labels[skel.index(name)], name
