"""fit_skeleton: a synthetic creature of rigid tubes on a known tree, a real non-humanoid
capture, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.errors import DynsurfError, InputError
from dynsurf.metrics import bbox_diagonal
from dynsurf.rig.fit import SkeletonFit, coverage_frames, fit_skeleton
from dynsurf.rig.skeleton import forward_kinematics, skin_vertices
from tests.conftest import load_capture
from tests.rig._creature import Creature, make_creature


@pytest.fixture(scope="module")
def creature() -> Creature:
    return make_creature(frames=30, seed=0)


@pytest.fixture(scope="module")
def creature_fit(creature: Creature) -> SkeletonFit:
    return fit_skeleton(creature.frames, creature.faces, max_joints=8)


def _reconstruct(fit: SkeletonFit) -> np.ndarray:
    g, p = forward_kinematics(fit.skeleton, fit.poses)
    return skin_vertices(fit.rest_vertices, fit.skin, fit.skeleton.rest_positions(), g, p)


def test_creature_tree_and_parts(creature: Creature, creature_fit: SkeletonFit) -> None:
    fit = creature_fit
    assert fit.skeleton.num_joints == 4  # chosen by error, not by the bound of 8
    assert fit.part is not None
    # every true bone lands in one fitted part, a different one each
    owner = [np.bincount(fit.part[creature.bone == b]).argmax() for b in range(4)]
    assert sorted(owner) == [0, 1, 2, 3]
    for b in range(4):
        assert (fit.part[creature.bone == b] == owner[b]).mean() > 0.95
    # the same tree, as undirected edges between true bones
    true_edges = {frozenset((b, int(p))) for b, p in enumerate(creature.parents) if p >= 0}
    inv = {o: b for b, o in enumerate(owner)}
    fit_edges = {frozenset((inv[j], inv[int(p)])) for j, p in enumerate(fit.skeleton.parents)
                 if p >= 0}
    assert fit_edges == true_edges


def test_creature_joints_and_reconstruction(creature: Creature,
                                            creature_fit: SkeletonFit) -> None:
    fit = creature_fit
    _, posed = forward_kinematics(fit.skeleton, fit.poses)
    owner = [np.bincount(fit.part[creature.bone == b]).argmax() for b in range(4)]
    # a non-root joint's pivot is the true pivot between its part and its parent's
    for b in range(4):
        j = owner[b]
        if fit.skeleton.parents[j] < 0:
            continue
        parent_bone = owner.index(int(fit.skeleton.parents[j]))
        # the shared pivot: the child's among the two true bones
        child = b if creature.parents[b] == parent_bone else parent_bone
        err = np.linalg.norm(posed[:, j] - creature.posed_pivots[:, child], axis=1)
        assert err.max() < 0.03, (b, err.max())
    e = np.linalg.norm(_reconstruct(fit) - creature.frames, axis=2)
    diag = bbox_diagonal(creature.frames)
    assert 100 * np.sqrt((e ** 2).mean()) / diag < 0.3
    assert fit.figures["rms_error_pct"] == pytest.approx(
        100 * np.sqrt((e ** 2).mean()) / diag, rel=1e-3)
    assert fit.poses.num_frames == creature.frames.shape[0]
    assert fit.skin.index.shape[1] <= 4
    assert fit.figures["humanoid"] is False and not any(fit.skeleton.labels)


def test_solve_poses_on_the_fitted_skeleton_poses_new_frames(creature: Creature,
                                                              creature_fit: SkeletonFit) -> None:
    # frames the fit never saw (another motion of the rigid creature): posed on the fixed
    # skeleton, skinned back within 0.1 % of the diagonal; in chunks or not, the same poses
    from dynsurf.errors import InvalidValueError
    from dynsurf.rig.fit import solve_poses

    fit = creature_fit
    new = make_creature(frames=12, seed=5).frames
    p = solve_poses(fit.skeleton, fit.skin, fit.rest_vertices, new)
    assert p.num_frames == 12 and p.num_joints == fit.skeleton.num_joints
    g, q = forward_kinematics(fit.skeleton, p)
    back = skin_vertices(fit.rest_vertices, fit.skin, fit.skeleton.rest_positions(), g, q)
    diag = float(np.linalg.norm(np.ptp(new.reshape(-1, 3), axis=0)))
    err = np.linalg.norm(back - new, axis=-1).mean() / diag
    assert err < 1e-3
    again = solve_poses(fit.skeleton, fit.skin, fit.rest_vertices, new, chunk=5)
    np.testing.assert_allclose(again.rotations, p.rotations, atol=1e-9)
    with pytest.raises(InvalidValueError, match="frames must be"):
        solve_poses(fit.skeleton, fit.skin, fit.rest_vertices, new[:, :10])


def test_separate_mesh_pieces_still_make_one_tree() -> None:
    c = make_creature(frames=30, seed=1, stitch=False)
    fit = fit_skeleton(c.frames, c.faces, max_joints=8)
    assert fit.skeleton.num_joints == 4
    assert (fit.skeleton.parents[1:] >= 0).all()
    e = np.linalg.norm(_reconstruct(fit) - c.frames, axis=2)
    assert 100 * np.sqrt((e ** 2).mean()) / bbox_diagonal(c.frames) < 1.0


def test_fit_is_deterministic(creature: Creature, creature_fit: SkeletonFit) -> None:
    again = fit_skeleton(creature.frames, creature.faces, max_joints=8)
    np.testing.assert_array_equal(again.skeleton.offsets, creature_fit.skeleton.offsets)
    np.testing.assert_array_equal(again.poses.rotations, creature_fit.poses.rotations)
    np.testing.assert_array_equal(again.skin.weight, creature_fit.skin.weight)


def test_max_joints_bounds_the_fit(creature: Creature) -> None:
    fit = fit_skeleton(creature.frames, creature.faces, max_joints=2)
    assert fit.skeleton.num_joints == 2
    assert fit.figures["rms_error_pct"] > 1.0  # two rigid parts cannot explain four bones


def test_progress_is_reported(creature: Creature) -> None:
    seen: list[str] = []
    fit_skeleton(creature.frames[:10], creature.faces, max_joints=3,
                 progress=lambda d, t, s: seen.append(s))
    assert any("pose" in s for s in seen) and any("rigid parts" in s for s in seen)


def test_coverage_frames_spreads_over_poses() -> None:
    t = np.linspace(0, 1, 50)
    frames = np.zeros((50, 4, 3), np.float32)
    frames[:, 1, 0] = np.where(t < 0.9, 0.0, 1.0)  # 45 identical poses, then 5 others
    chosen = coverage_frames(frames, 2)
    assert chosen.tolist()[0] == 0 and chosen[1] >= 45


@pytest.mark.parametrize("change, message", [
    ("nan", "NaN"), ("one_frame", "at least 2 frames"), ("few_vertices", "at least 8"),
    ("bad_faces", "outside"), ("flat", "shape"),
])
def test_bad_input_is_one_clear_error(creature: Creature, change: str, message: str) -> None:
    v, f = creature.frames.copy(), creature.faces
    if change == "nan":
        v[3, 5, 1] = np.nan
    elif change == "one_frame":
        v = v[:1]
    elif change == "few_vertices":
        v, f = v[:, :5], np.array([[0, 1, 2], [2, 3, 4]], np.int32)
    elif change == "bad_faces":
        f = f.copy()
        f[0, 0] = v.shape[1]
    else:
        v = v.reshape(v.shape[0], -1)
    with pytest.raises(InputError, match=message) as info:
        fit_skeleton(v, f)
    if change == "nan":
        assert "frame 3" in str(info.value)
    with pytest.raises(DynsurfError):
        fit_skeleton(creature.frames, creature.faces, max_joints=0)


@pytest.mark.slow
def test_chicken_fits_and_is_not_humanoid() -> None:
    v, f = load_capture("chickenCrossing", slice(0, 400, 40))
    fit = fit_skeleton(v, f, max_joints=8)
    assert 3 <= fit.skeleton.num_joints <= 8
    assert not any(fit.skeleton.labels)
    e = np.linalg.norm(_reconstruct(fit) - v, axis=2)
    assert 100 * np.sqrt((e ** 2).mean()) / bbox_diagonal(v) < 1.5
