"""The pybullet humanoid clips: parsing, validation, resampling and loop closure."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dynsurf.data.sample.clips import (
    CHANNELS,
    available_clips,
    clip_path,
    load_motion,
    read_clip,
    resolve_clip_names,
)
from dynsurf.errors import InputError

EXPECTED = {
    "walk", "run", "jump", "spinkick", "crawl", "dance_a", "dance_b", "punch", "cartwheel",
    "getup_facedown", "getup_faceup", "spin", "backflip", "kick", "roll",
}


def _rot_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (degrees) between rotation matrices, elementwise over leading axes."""
    tr = np.einsum("...ij,...ij->...", a, b)
    return np.degrees(np.arccos(np.clip((tr - 1) / 2, -1, 1)))


def test_all_fifteen_clips_parse_with_about_1600_frames() -> None:
    assert set(available_clips()) == EXPECTED
    total = sum(len(read_clip(n).times) for n in available_clips())
    assert 1500 <= total <= 1700
    for n in available_clips():
        raw = read_clip(n)
        for r in raw.rotations:  # quaternions were normalised: proper rotations
            m = r.as_matrix()
            assert np.allclose(np.linalg.det(m), 1.0)


def test_unknown_clip_is_refused_listing_the_valid_names() -> None:
    with pytest.raises(InputError) as e:
        resolve_clip_names("walk,moonwalk")
    msg = str(e.value)
    assert "moonwalk" in msg and "walk" in msg and "cartwheel" in msg and "all" in msg
    assert resolve_clip_names("all") == available_clips()
    assert resolve_clip_names(" run , walk ") == ["run", "walk"]


def test_malformed_clip_names_the_file_and_frame(tmp_path) -> None:
    good = json.loads(clip_path("walk").read_text())
    bad = dict(good, Frames=[*good["Frames"][:5], good["Frames"][5][:40], *good["Frames"][6:]])
    p = tmp_path / "humanoid3d_broken.txt"
    p.write_text(json.dumps(bad))
    with pytest.raises(InputError) as e:
        read_clip("broken", p)
    assert str(p) in str(e.value) and "frame 5" in str(e.value)
    p.write_text("{not json")
    with pytest.raises(InputError, match="not a readable"):
        read_clip("broken", p)


def test_resampling_keeps_duration_and_matches_source_frames() -> None:
    # punch: 30 fps, not cyclic; resampled at 30 fps it must reproduce the file's frames
    raw = read_clip("punch")
    m = load_motion("punch", 30.0)
    assert len(m) == len(raw.times)
    for j, r in enumerate(raw.rotations):
        assert _rot_angle(m.rotations[:, j], r.as_matrix()).max() < 0.05
    assert np.allclose(m.root_pos, raw.root_pos, atol=1e-6)
    # at 60 fps: twice the frames, odd frames halfway (positions linear)
    m60 = load_motion("punch", 60.0)
    assert len(m60) == 2 * len(raw.times) - 1
    assert np.allclose(m60.root_pos[1], 0.5 * (raw.root_pos[0] + raw.root_pos[1]), atol=1e-6)
    # 60 fps source clip down to 30 fps
    cart = load_motion("cartwheel", 30.0)
    raw_c = read_clip("cartwheel")
    assert len(cart) == round(raw_c.times[-1] * 30)


@pytest.mark.parametrize("name", ["walk", "run", "jump", "dance_a", "spin"])
def test_cyclic_clip_wraps_without_a_duplicated_frame(name: str) -> None:
    m = load_motion(name, 30.0)
    assert m.loop == "wrap"
    rot = m.rotations[:, 1:]  # local joint rotations (the root's is world)
    steps = _rot_angle(rot[1:], rot[:-1]).max(axis=1)
    wrap = _rot_angle(rot[0], rot[-1]).max()
    typical = np.median(steps)
    # the last frame is one step before the first, not a copy of it and not a jump
    assert 0.2 * typical < wrap < 2.5 * typical, (wrap, typical)
    # the closure spread over the cycle stays small for each frame
    raw = read_clip(name)
    assert m.loop_correction_deg < 40
    assert np.isclose(len(m) / m.fps, raw.times[-1], atol=0.5 / m.fps)


def test_hinge_channels_rotate_about_z() -> None:
    m = load_motion("walk", 30.0)
    for j, (_, _, kind) in enumerate(CHANNELS):
        if kind == "hinge":
            assert np.allclose(m.rotations[:, j, :, 2], [0, 0, 1], atol=1e-9)
