"""Quality of the built-in sample: limbs follow the mocap, feet on the floor, seamless loops,
determinism. Uses the session-wide low-resolution sample (walk, run, jump, dance_a)."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.data.dataset import Dataset
from dynsurf.data.sample import body as body_mod
from dynsurf.data.sample.clips import load_motion
from dynsurf.data.sample.generate import build_sample, pose_clip
from dynsurf.data.sample.retarget import LIMB_ENDS, MOCAP_LIMB_ENDS, build_retarget
from dynsurf.data.sample.skeleton import JOINTS, forward_kinematics, load_skeleton
from tests.conftest import SAMPLE_CLIPS

CLIPS = SAMPLE_CLIPS.split(",")
UPRIGHT = ["walk", "run", "jump", "dance_a"]


@pytest.fixture(scope="module")
def sample(low_res_sample) -> Dataset:
    return Dataset.open(low_res_sample)


@pytest.fixture(scope="module")
def posed():
    """Each clip retargeted onto the default low-resolution body, with anny's posed joints."""
    model = body_mod.load_model("low")
    rest = body_mod.rest_body(model, body_mod.DEFAULT_PHENOTYPE)
    skel = load_skeleton()
    rt = build_retarget(skel, rest)
    out = {}
    for clip in CLIPS:
        m = load_motion(clip, 30.0)
        out[clip] = (rest, m, pose_clip(model, rest, rt, skel, m), forward_kinematics(skel, m))
    return out


def test_layout_and_metadata(sample: Dataset) -> None:
    assert sample.motion_names == CLIPS
    assert sample.num_vertices == 1229 and sample.faces.shape == (2454, 3)
    assert sample.meta.up_axis == "y" and sample.meta.units == "m" and sample.fps == 30
    assert sample.meta.extra["anny_topology"] == "notoes_collapse10pc"
    for s in sample.meta.motions:
        assert s.root == "pelvis" and s.centred
        assert s.extra["clip_file"].endswith(f"humanoid3d_{s.name}.txt")
        assert s.extra["loop"] == "wrap"
        assert set(s.extra["phenotype"]) == set(body_mod.DEFAULT_PHENOTYPE)
    assert 1.5 < sample.meta.extra["bodies"][0]["height_m"] < 2.0  # a human's height


def test_stored_vertices_are_the_pelvis_relative_retargeted_mesh(sample, posed) -> None:
    for clip in CLIPS:
        seq = sample.motion(clip)
        _, _, pc, _ = posed[clip]
        assert np.allclose(seq.root, pc.pelvis, atol=1e-5)
        assert np.allclose(seq.captured(), pc.vertices, atol=1e-4)
        # translation only: the pelvis sits at the origin of the stored vertices
        rest, *_ = posed[clip]
        hips = [rest.bone_labels.index(b) for b in ("upperleg01.L", "upperleg01.R")]
        hip_centre = pc.joints[:, hips].mean(axis=1)
        assert np.abs(hip_centre - seq.root).max() < 1e-6


@pytest.mark.parametrize("clip", CLIPS)
def test_limbs_follow_the_mocap_skeleton(posed, clip: str) -> None:
    rest, _, pc, (_, mocap_joints) = posed[clip]
    for limb, (a, b) in LIMB_ENDS.items():
        ia, ib = rest.bone_labels.index(a), rest.bone_labels.index(b)
        ma, mb = (JOINTS.index(j) for j in MOCAP_LIMB_ENDS[limb])
        d_anny = pc.joints[:, ib] - pc.joints[:, ia]
        d_mocap = mocap_joints[:, mb] - mocap_joints[:, ma]
        cos = (d_anny * d_mocap).sum(-1) / (
            np.linalg.norm(d_anny, axis=-1) * np.linalg.norm(d_mocap, axis=-1)
        )
        worst = np.degrees(np.arccos(np.clip(cos, -1, 1))).max()
        assert worst < 3.0, (clip, limb, worst)


@pytest.mark.parametrize("clip", CLIPS)
def test_mesh_limb_axes_follow_the_mocap(sample, posed, clip: str) -> None:
    """Independent of anny's joints: the main axis of the stored mesh's shin and forearm
    vertices points along the mocap's shin / forearm, to within the rest-pose mismatch."""
    model = body_mod.load_model("low")
    rest, _, _, (_, mocap_joints) = posed[clip]
    w = model.vertex_bone_weights.numpy()
    idx = model.vertex_bone_indices.numpy()
    verts = np.asarray(sample.motion(clip).vertices)
    for limb, bones in (("right_knee", ("lowerleg01.R", "lowerleg02.R")),
                        ("left_elbow", ("lowerarm01.L", "lowerarm02.L"))):
        ids = [rest.bone_labels.index(b) for b in bones]
        share = (w * np.isin(idx, ids)).sum(axis=1)
        part = share > 0.8
        assert part.sum() >= 10

        def axis(p: np.ndarray) -> np.ndarray:
            return np.linalg.svd(p - p.mean(0), full_matrices=False)[2][0]

        a, b = (JOINTS.index(j) for j in MOCAP_LIMB_ENDS[limb])
        ra, rb = LIMB_ENDS[limb]
        rest_dir = rest.head(rb) - rest.head(ra)
        offset = np.degrees(np.arccos(abs(axis(rest.vertices[part]) @ rest_dir)
                                      / np.linalg.norm(rest_dir)))
        for k in range(0, len(verts), 7):
            d = mocap_joints[k, b] - mocap_joints[k, a]
            ang = np.degrees(np.arccos(abs(axis(verts[k, part]) @ d) / np.linalg.norm(d)))
            assert ang < offset + 6.0, (clip, limb, k, ang, offset)


@pytest.mark.parametrize("clip", UPRIGHT)
def test_feet_stay_on_not_in_the_floor(sample, clip: str) -> None:
    world = sample.motion(clip).captured()
    lowest = world[..., 1].min(axis=1)
    assert lowest.min() > -0.02  # no floor penetration beyond 2 cm
    assert lowest.min() < 0.01  # touches the floor
    # most frames have a foot on the ground (a jump or run has some flight frames)
    assert np.mean(lowest < 0.03) > 0.4, np.round(lowest, 3)


@pytest.mark.parametrize("clip", CLIPS)
def test_loop_wraps_without_duplicated_frame(sample, clip: str) -> None:
    v = np.asarray(sample.motion(clip).vertices)
    step = np.linalg.norm(np.diff(v, axis=0), axis=-1).mean(axis=1)
    wrap = np.linalg.norm(v[-1] - v[0], axis=-1).mean()
    typical = float(np.median(step))
    assert 0.3 * typical < wrap < 2.0 * typical, (clip, wrap, typical)


@pytest.mark.slow
def test_several_bodies_are_deterministic_and_different(tmp_path) -> None:
    a = Dataset.open(build_sample(tmp_path / "a", clips="walk", resolution="low",
                                  bodies=2, seed=7))
    b = Dataset.open(build_sample(tmp_path / "b", clips="walk", resolution="low",
                                  bodies=2, seed=7))
    c = Dataset.open(build_sample(tmp_path / "c", clips="walk", resolution="low",
                                  bodies=2, seed=8))
    assert a.motion_names == ["b1-walk", "b2-walk"]
    for n in a.motion_names:
        assert np.array_equal(a.motion(n).vertices, b.motion(n).vertices)
        assert np.array_equal(a.motion(n).root, b.motion(n).root)
    assert a.meta.extra["bodies"] == b.meta.extra["bodies"]
    # b1 is the default body whatever the seed; b2 is drawn from the seed
    assert np.array_equal(a.motion("b1-walk").vertices, c.motion("b1-walk").vertices)
    assert a.meta.extra["bodies"][1]["phenotype"] != c.meta.extra["bodies"][1]["phenotype"]
    v1 = np.asarray(a.motion("b1-walk").vertices)
    v2 = np.asarray(a.motion("b2-walk").vertices)
    assert np.linalg.norm(v1 - v2, axis=-1).mean() > 0.01  # a different body shape
    for body in a.meta.extra["bodies"]:
        assert 1.4 < body["height_m"] < 2.1


def test_interrupted_build_leaves_nothing_behind(tmp_path) -> None:
    out = tmp_path / "s"

    def stop(done: int, total: int, name: str) -> None:
        if done == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_sample(out, clips="walk,run", resolution="low", progress=stop)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
