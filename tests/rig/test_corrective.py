"""The corrective (pose to surface): unskinning inverts the skinning, a captured pose gives
back its captured surface, poses held out of the fit beat the skinning alone, poses far from
the capture are never made worse, and the kind is chosen by measurement."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.errors import FormatError, InvalidValueError
from dynsurf.rig.corrective import (
    MAX_COMPONENTS,
    PoseCorrective,
    fit_corrective,
    pose_features,
    unskin,
)
from dynsurf.rig.rig import Rig
from dynsurf.rig.skeleton import Poses, Skeleton, SkinWeights, forward_kinematics, skin_vertices
from tests.rig._chain import captured, chain, poses, tube


def _err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b, axis=-1).mean())


@pytest.fixture(scope="module")
def fitted() -> tuple[Rig, Poses, np.ndarray]:
    c = chain()
    p = poses(120)
    V = captured(c, p)
    cor = fit_corrective(c.skeleton, c.skin, c.rest, p, V, components=8)
    assert isinstance(cor, PoseCorrective)
    return Rig(c.skeleton, c.skin, c.rest, {"m": p}, cor), p, V


def test_unskin_inverts_the_skinning() -> None:
    c = chain()
    p = poses(5, seed=1)
    shaped = c.rest + np.random.default_rng(0).normal(0, 0.01, c.rest.shape).astype(np.float32)
    g, q = forward_kinematics(c.skeleton, p)
    world = skin_vertices(shaped, c.skin, c.skeleton.rest_positions(), g, q)
    back = unskin(world, c.skeleton, c.skin, p)
    np.testing.assert_allclose(back, np.repeat(shaped[None], 5, 0), atol=1e-5)


def test_pose_features_are_zero_at_rest() -> None:
    c = chain()
    f = pose_features(Poses.rest(c.skeleton, 3))
    assert f.shape == (3, 9 * 2) and not f.any()


def test_a_captured_pose_gives_back_the_captured_surface(fitted) -> None:
    rig, p, V = fitted
    assert rig.corrective is not None and rig.corrective.basis.shape[1:] == V.shape[1:]
    skin_alone = _err(rig.skinning(p), V)
    assert skin_alone > 1e-3  # the bulge is real: skinning alone misses it
    assert _err(rig.pose_surface(p), V) < 0.01 * skin_alone


def test_held_out_poses_beat_the_skinning_alone(fitted) -> None:
    rig, _, _ = fitted
    ph = poses(40, seed=7, phase=0.9)  # the same kind of motion, other frames
    Vh = captured(chain(), ph)
    assert _err(rig.pose_surface(ph), Vh) < 0.3 * _err(rig.skinning(ph), Vh)


def test_far_from_the_capture_it_fades_and_stays_bounded(fitted) -> None:
    rig, p, V = fitted
    cor = rig.corrective
    assert isinstance(cor, PoseCorrective)
    far = poses(30, seed=5, scale=4.0)  # bends four times as far as anything captured
    Vf = captured(chain(), far)
    assert _err(rig.pose_surface(far), Vf) <= _err(rig.skinning(far), Vf)
    c = cor.coefficients(far)
    assert (c >= cor.lo - 1e-5).all() and (c <= cor.hi + 1e-5).all()
    # the added shape stays of the order of the largest captured residual (the box of
    # coefficients is the captured range widened by 10 % on each side)
    added = np.abs(np.tensordot(c, cor.basis, axes=1)).max()
    captured_residual = np.abs(unskin(V, rig.skeleton, rig.skin, p) - rig.rest_vertices).max()
    assert added <= 2.0 * captured_residual
    # beyond fade_far only the RBF's (vanishing) tails remain
    d = cor.nearest_distance(far)
    beyond = d > cor.fade_far
    if beyond.any() and cor.kind != "linear":
        assert np.abs(c[beyond]).max() <= np.abs(cor.coefficients(p)).max()


@pytest.mark.slow
def test_the_kind_is_chosen_by_measurement() -> None:
    c = chain()
    p = poses(80)
    V = captured(c, p)
    cor = fit_corrective(c.skeleton, c.skin, c.rest, p, V, components=6)
    assert cor is not None
    scores = cor.figures["validation_rms"]
    assert scores["none"] > 0 and cor.figures["chosen"] == cor.kind
    best = min((v for k, v in scores.items() if k != "none"))
    # both splits of the residual are scored: one part per joint, and one part for the whole
    assert any(k.startswith("whole ") for k in scores) and "local" in scores
    prefix = "whole " if cor.figures["structure"] == "whole" else ""
    chosen = [v for k, v in scores.items() if k.startswith(prefix + cor.kind)]
    assert min(chosen) == best
    # pure skinning (no detail to add): skinning alone measures best, no corrective
    g, q = forward_kinematics(c.skeleton, p)
    plain = skin_vertices(c.rest, c.skin, c.skeleton.rest_positions(), g, q)
    assert fit_corrective(c.skeleton, c.skin, c.rest, p, plain) is None


@pytest.mark.slow
def test_forced_kinds_and_bounds() -> None:
    c = chain()
    p = poses(60)
    V = captured(c, p)
    for kind in ("linear", "rbf", "hybrid"):
        cor = fit_corrective(c.skeleton, c.skin, c.rest, p, V, components=3, kind=kind)
        assert cor is not None and cor.kind == kind and cor.num_components == 3
    with pytest.raises(InvalidValueError, match="components"):
        fit_corrective(c.skeleton, c.skin, c.rest, p, V, components=MAX_COMPONENTS + 1)
    with pytest.raises(InvalidValueError, match="kind"):
        fit_corrective(c.skeleton, c.skin, c.rest, p, V, kind="spline")
    with pytest.raises(InvalidValueError, match="structure"):
        fit_corrective(c.skeleton, c.skin, c.rest, p, V, structure="global")
    whole = fit_corrective(c.skeleton, c.skin, c.rest, p, V, components=3, structure="whole")
    assert whole is not None and whole.masks is not None and whole.masks.shape[0] == 1
    with pytest.raises(InvalidValueError, match="frames must be"):
        unskin(V[:3], c.skeleton, c.skin, p)


JOINTS_Y = (0.0, 0.4, 0.8, 1.0)  # root, mid, tip, end: a four-joint tube


def _chain4() -> tuple[Skeleton, SkinWeights, np.ndarray]:
    """A tube with four joints in a chain (root, mid, tip, end), each vertex blending the two
    joints nearest its height over +-0.1 around each joint."""
    rest, _ = tube()
    skel = Skeleton(("root", "mid", "tip", "end"), np.array([-1, 0, 1, 2]),
                    np.array([[0.0, 0.0, 0.0], [0.0, 0.4, 0.0], [0.0, 0.4, 0.0],
                              [0.0, 0.2, 0.0]]), ("", "", "", ""))
    y = rest[:, 1].astype(np.float64)
    seg = np.searchsorted(np.asarray(JOINTS_Y), y, side="right") - 1
    idx = np.stack([seg, seg], 1).astype(np.int32)
    w = np.tile(np.array([1.0, 0.0], np.float32), (len(y), 1))
    for k in (1, 2, 3):
        d = y - JOINTS_Y[k]
        m = np.abs(d) < 0.1
        t = (d[m] + 0.1) / 0.2
        idx[m] = [k - 1, k]
        w[m] = np.stack([1.0 - t, t], 1)
    return skel, SkinWeights(idx, w), rest


def _poses4(frames: int, *, seed: int = 0, end: float | None = None) -> Poses:
    """Smooth bends of mid, tip and end about Z (the end at `end` radians when given)."""
    from scipy.spatial.transform import Rotation

    t = np.linspace(0, 2 * np.pi, frames)
    rng = np.random.default_rng(seed)
    ang = np.stack([0.6 * np.sin(t) + 0.05 * rng.standard_normal(frames),
                    0.8 * np.sin(2 * t + 0.3),
                    0.5 * np.sin(3 * t + 1.0) if end is None else np.full(frames, end)], 1)
    rot = np.zeros((frames, 4, 4))
    rot[:, 0] = Rotation.from_euler("y", (0.3 * t)[:, None]).as_quat()
    for k in range(3):
        rot[:, k + 1] = Rotation.from_euler("z", ang[:, k:k + 1]).as_quat()
    return Poses(rot, np.stack([0.1 * t, np.zeros(frames), np.zeros(frames)], 1))


def _captured4(skel: Skeleton, skin: SkinWeights, rest: np.ndarray, p: Poses) -> np.ndarray:
    """The skinning of the tube plus a bulge around each bent joint growing with its bend."""
    from scipy.spatial.transform import Rotation

    ang = Rotation.from_quat(p.rotations[:, 1:].reshape(-1, 4)).magnitude().reshape(-1, 3)
    y = rest[:, 1].astype(np.float64)
    radial = rest.astype(np.float64).copy()
    radial[:, 1] = 0.0
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    bulge = sum(0.04 * ang[:, k, None] ** 2 * np.exp(-((y - JOINTS_Y[k + 1]) / 0.08) ** 2)
                for k in range(3))  # (T, N)
    g, q = forward_kinematics(skel, p)
    return np.stack([skin_vertices(rest + bulge[t][:, None] * radial, skin,
                                   skel.rest_positions(), g[t:t + 1], q[t:t + 1])[0]
                     for t in range(p.num_frames)])


@pytest.mark.slow
def test_a_far_pose_in_one_limb_changes_the_surface_only_near_that_limb() -> None:
    # issue 18's kick: one limb far from anything captured, the rest near. The corrective is
    # local: away from the far joint the captured detail is kept exactly, and where the far
    # joint matters the surface is no worse than the skinning alone. (A corrective whose
    # distance and fade are of the whole pose drops the detail everywhere: this failed.)
    skel, skin, rest = _chain4()
    p = _poses4(90)
    cor = fit_corrective(skel, skin, rest, p, _captured4(skel, skin, rest, p), components=8,
                         structure="local")
    assert isinstance(cor, PoseCorrective) and cor.figures["structure"] == "local"
    rig = Rig(skel, skin, rest, {"m": p}, cor)
    near = _poses4(30, seed=3)
    far = _poses4(30, seed=3, end=2.8)  # captured end bends stay within +-0.55 rad
    y = rest[:, 1]
    away = y < 0.65  # the root and mid bones, two joints from the end
    end = y > 0.85  # the vertices the end joint moves
    added_near = np.tensordot(cor.coefficients(near), cor.basis, axes=1)  # (T, N, 3)
    added_far = np.tensordot(cor.coefficients(far), cor.basis, axes=1)
    kept = np.abs(added_near[:, away]).max()
    assert kept > 1e-3  # the bulge at the mid joint is captured detail ...
    np.testing.assert_allclose(added_far[:, away], added_near[:, away], atol=1e-4 * kept)
    # ... kept where the far joint does not reach; near it no worse than skinning alone
    truth = _captured4(skel, skin, rest, far)
    e_surf = np.linalg.norm(rig.pose_surface(far) - truth, axis=-1)
    e_skin = np.linalg.norm(rig.skinning(far) - truth, axis=-1)
    assert e_surf[:, end].mean() <= e_skin[:, end].mean() + 1e-6
    assert e_surf[:, end].max() <= e_skin[:, end].max() + 1e-6
    assert e_surf[:, away].mean() < 0.3 * e_skin[:, away].mean()
    assert e_surf.max() <= e_skin.max() + 1e-6


def test_pose_surface_in_chunks_is_the_per_frame_skinning_of_the_shaped_rest(fitted) -> None:
    rig, p, _ = fitted
    cor = rig.corrective
    assert cor is not None
    c = cor.coefficients(p)
    g, q = forward_kinematics(rig.skeleton, p)
    rj = rig.skeleton.rest_positions()
    ref = np.stack([skin_vertices(rig.rest_vertices + np.tensordot(c[t], cor.basis, axes=1),
                                  rig.skin, rj, g[t:t + 1], q[t:t + 1])[0]
                    for t in range(p.num_frames)])
    for chunk in (1, 7, 1000):
        np.testing.assert_allclose(rig.pose_surface(p, chunk=chunk), ref, rtol=0, atol=1e-6)


def test_the_corrective_round_trips_its_parts(fitted) -> None:
    rig, p, _ = fitted
    cor = rig.corrective
    assert isinstance(cor, PoseCorrective) and cor.masks is not None
    back = PoseCorrective.from_arrays(cor.to_arrays(), cor.params())
    np.testing.assert_array_equal(back.coefficients(p), cor.coefficients(p))
    assert cor.region_distances(p).shape == (p.num_frames, len(cor.masks))
    bad = cor.to_arrays()
    bad["region"] = np.full_like(bad["region"], len(cor.masks))
    with pytest.raises(FormatError, match="region"):
        PoseCorrective.from_arrays(bad, cor.params())
