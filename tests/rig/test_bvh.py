"""The strict BVH reader: a small file with a hand-computed answer, the conventions (any
rotation order, position channels, End Sites), and hostile files, each one InputError
naming the file and line."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dynsurf.errors import InputError
from dynsurf.rig.motion_files import bvh, format_of, read_motion
from dynsurf.rig.skeleton import MAX_JOINTS, forward_kinematics

GOOD = """HIERARCHY
ROOT Hips
{
  OFFSET 0 100 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT LeftUpLeg
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -50 0
    }
  }
  JOINT Spine
  {
    OFFSET 0 20 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 30 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
0 100 0 0 0 0 0 0 0 0 0 0
5 90 -3 90 0 0 0 90 0 30 0 90
"""


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _write(tmp_path: Path, text: str | bytes, name: str = "m.bvh") -> Path:
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


def test_small_file_matches_hand_computed_kinematics(tmp_path: Path) -> None:
    clip = read_motion(_write(tmp_path, GOOD))
    sk = clip.skeleton
    assert sk.names == ("Hips", "LeftUpLeg", "LeftUpLeg_end", "Spine", "Spine_end")
    assert list(sk.parents) == [-1, 0, 1, 0, 3]
    assert clip.fps == pytest.approx(25.0)
    assert clip.num_frames == 2
    assert clip.units_scale == 0.01  # 180 units tall: centimetres
    _, p = forward_kinematics(sk, clip.poses)
    # frame 0: the rest pose
    np.testing.assert_allclose(p[0], [[0, 100, 0], [10, 100, 0], [10, 50, 0], [0, 120, 0],
                                      [0, 150, 0]], atol=1e-9)
    # frame 1, by hand: root Rz(90) Rx(0) Ry(0); the leg Rz(0) Rx(90) Ry(0) (ZXY order);
    # the spine Rx(30) Ry(0) Rz(90) (XYZ order)
    root = np.array([5.0, 90.0, -3.0])
    g0 = _rz(90)
    g_leg = g0 @ _rx(90)
    g_spine = g0 @ _rx(30) @ _rz(90)
    want = [root, root + g0 @ [10, 0, 0], root + g0 @ [10, 0, 0] + g_leg @ [0, -50, 0],
            root + g0 @ [0, 20, 0], root + g0 @ [0, 20, 0] + g_spine @ [0, 30, 0]]
    np.testing.assert_allclose(p[1], np.array(want), atol=1e-9)


def test_rotation_order_is_the_channel_order(tmp_path: Path) -> None:
    """The same three angles in two channel orders are two different rotations, each the
    product of the axis rotations in file order."""
    for order, mat in (("Xrotation Yrotation Zrotation", _rx(20) @ _ry(30) @ _rz(40)),
                       ("Zrotation Yrotation Xrotation", _rz(20) @ _ry(30) @ _rx(40))):
        text = (f"HIERARCHY\nROOT a\n{{\nOFFSET 0 0 0\nCHANNELS 3 {order}\nEnd Site\n{{\n"
                "OFFSET 0 1 0\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n20 30 40\n")
        clip = read_motion(_write(tmp_path, text))
        np.testing.assert_allclose(clip.poses.matrices()[0, 0], mat, atol=1e-12)


def test_position_channels_on_a_child_replace_its_offset(tmp_path: Path) -> None:
    text = ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 0\nJOINT b\n{\nOFFSET 1 0 0\n"
            "CHANNELS 3 Xposition Yposition Zposition\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n}\n"
            "MOTION\nFrames: 2\nFrame Time: 0.5\n0 2 0\n0 2 0\n")
    clip = read_motion(_write(tmp_path, text))
    np.testing.assert_allclose(clip.skeleton.offsets[1], [0, 2, 0])
    assert not any("translates" in n for n in clip.notes)
    moving = text.replace("0 2 0\n0 2 0\n", "0 2 0\n0 3 0\n")
    clip = read_motion(_write(tmp_path, moving))
    assert any("translates" in n for n in clip.notes)


def test_humanoid_names_become_labels(tmp_path: Path) -> None:
    names = ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot",
             "Spine", "LeftArm", "LeftForeArm", "RightArm", "RightForeArm", "Head"]
    from dynsurf.rig.motion_files.base import name_labels

    labels = name_labels(tuple(names))
    assert labels[names.index("LeftLeg")] == "left_lower_leg"
    assert labels[names.index("RightForeArm")] == "right_lower_arm"
    assert labels[0] == "hips"
    assert name_labels(("root", "lfemur", "ltibia", "rfemur", "rtibia", "lhumerus",
                        "rhumerus"))[1] == "left_upper_leg"
    unreal = name_labels(("pelvis", "thigh_l", "calf_l", "thigh_r", "calf_r", "upperarm_l",
                          "upperarm_r"))
    assert unreal[:3] == ("hips", "left_upper_leg", "left_lower_leg")
    assert name_labels(("a", "LeftLeg")) == ("", "")  # not a humanoid: nothing labelled


def test_format_by_suffix(tmp_path: Path) -> None:
    assert format_of("x.BVH").name == "bvh"
    assert format_of("humanoid3d_walk.txt").name == "deepmimic"
    with pytest.raises(InputError, match="unknown motion file type '.fbx'"):
        format_of(tmp_path / "x.fbx")


def _deep(n: int) -> str:
    head = "HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
    body = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation "
                   "Yrotation\n" for i in range(1, n))
    return head + body + "}\n" * n + "MOTION\nFrames: 1\nFrame Time: 0.1\n" + "0 " * 3 * n + "\n"


def _motion(frames: str, header: str = "Frames: 2\nFrame Time: 0.04\n") -> str:
    return GOOD.split("MOTION\n")[0] + "MOTION\n" + header + frames


GOOD_ROWS = GOOD.split("Frame Time: 0.04\n")[1]

HOSTILE: list[tuple[str, str | bytes, str]] = [
    ("empty", "", r"line 1: the file ends where HIERARCHY was expected"),
    ("not bvh", "hello world\n", r"line 1: expected HIERARCHY"),
    ("truncated hierarchy", GOOD[:GOOD.index("JOINT Spine")],
     r"line 15: the file ends where a joint or MOTION"),
    ("truncated motion", GOOD.rsplit("\n", 2)[0] + "\n", r"line 29: the file ends after 1 of "
     r"the 2 frames"),
    ("short frame", _motion("0 100 0 0 0 0 0 0 0 0 0\n" + GOOD_ROWS.split("\n")[1] + "\n"),
     r"line 28: frame 0: 11 numbers, the hierarchy declares 12 channels"),
    ("nan", _motion(GOOD_ROWS.replace("5 90", "nan 90")),
     r"line 29: frame 1: NaN or infinite value"),
    ("inf", _motion(GOOD_ROWS.replace("5 90", "inf 90")), r"line 29: frame 1: NaN"),
    ("word in data", _motion(GOOD_ROWS.replace("5 90", "five 90")),
     r"line 29: frame 1: 'five' is not a number"),
    ("huge frames", _motion(GOOD_ROWS, f"Frames: {bvh.MAX_FRAMES + 1}\nFrame Time: 0.04\n"),
     r"line 26: Frames: \d+ is out of range"),
    ("negative frames", _motion(GOOD_ROWS, "Frames: -2\nFrame Time: 0.04\n"),
     r"line 26: Frames: -2 is out of range"),
    # regressions of issue 16's probe: Python's int() and float() read "1_0" as 10
    ("underscore frames", _motion(GOOD_ROWS, "Frames: 0_2\nFrame Time: 0.04\n"),
     r"line 26: Frames: '0_2' is not a whole number"),
    ("underscore frame time", _motion(GOOD_ROWS, "Frames: 2\nFrame Time: 0.0_4\n"),
     r"line 27: Frame Time: '0.0_4' is not a number"),
    ("underscore in data", _motion(GOOD_ROWS.replace("5 90", "5 9_0")),
     r"line 29: frame 1: '9_0' is not a number"),
    ("underscore offset", GOOD.replace("OFFSET 0 100 0", "OFFSET 0 1_00 0"),
     r"line 4: OFFSET: '1_00' is not a number"),
    ("zero frame time", _motion(GOOD_ROWS, "Frames: 2\nFrame Time: 0\n"),
     r"line 27: Frame Time: 0 is out of range"),
    ("nan frame time", _motion(GOOD_ROWS, "Frames: 2\nFrame Time: nan\n"),
     r"line 27: Frame Time: nan is out of range"),
    ("extra frame", _motion(GOOD_ROWS + "0 " * 12 + "\n"), r"line 30: more data after the 2"),
    ("seven channels", GOOD.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                                    "CHANNELS 7 Zrotation Xrotation Yrotation"),
     r"line 9: CHANNELS needs a count from 0 to 6"),
    ("count mismatch", GOOD.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                                    "CHANNELS 2 Zrotation Xrotation Yrotation"),
     r"line 9: CHANNELS needs a count"),
    ("unknown channel", GOOD.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                                     "CHANNELS 3 Zrotation Xrotation Wrotation"),
     r"line 9: unknown channel 'Wrotation'"),
    ("channel twice", GOOD.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                                   "CHANNELS 3 Zrotation Xrotation Zrotation"),
     r"line 9: channel Zrotation twice"),
    ("nan offset", GOOD.replace("OFFSET 10 0 0", "OFFSET nan 0 0"),
     r"line 8: OFFSET: 'nan' is not finite"),
    ("huge offset", GOOD.replace("OFFSET 10 0 0", "OFFSET 1e300 0 0"),
     r"line 8: OFFSET: 1e300 is out of range"),
    ("short offset", GOOD.replace("OFFSET 10 0 0", "OFFSET 10 0"),
     r"line 8: OFFSET needs 3 numbers"),
    ("missing offset", GOOD.replace("    OFFSET 10 0 0\n", ""),
     r"line 13: 'LeftUpLeg' has no OFFSET"),
    ("duplicate name", GOOD.replace("JOINT Spine", "JOINT LeftUpLeg"),
     r"line 15: two joints are called 'LeftUpLeg'"),
    ("missing brace", GOOD.replace("}\nMOTION", "MOTION"),
     r"line 24: MOTION before the block of 'Hips'"),
    ("stray brace", GOOD.replace("MOTION", "}\nMOTION"), r"line 25: '}' without an open block"),
    ("two roots", GOOD.replace("MOTION", "ROOT b\n{\nOFFSET 0 0 0\n}\nMOTION"),
     r"line 25: a second ROOT"),
    ("too many joints (deep nesting)", _deep(MAX_JOINTS + 1),
     rf"line \d+: more than {MAX_JOINTS} joints"),
    ("not utf-8", GOOD.replace("Spine", "Sp\xffine").encode("latin-1"),
     r"line 15: not UTF-8 text \(byte 0xff\)"),
    ("binary", b"\x00\x01\x02\xfe\xff" * 20, r"line 1: not UTF-8 text|line 1: expected HIER"),
]


@pytest.mark.parametrize("case", HOSTILE, ids=[c[0] for c in HOSTILE])
def test_hostile_files_each_give_one_error_naming_file_and_line(
        tmp_path: Path, case: tuple[str, str | bytes, str]) -> None:
    _, text, pattern = case
    p = _write(tmp_path, text)
    with pytest.raises(InputError, match=pattern) as e:
        read_motion(p)
    assert str(e.value).startswith(f"{p}: line ")


def test_deep_but_legal_nesting_reads_without_recursion(tmp_path: Path) -> None:
    clip = read_motion(_write(tmp_path, _deep(MAX_JOINTS)))
    assert clip.skeleton.num_joints == MAX_JOINTS
    assert clip.skeleton.parents[-1] == MAX_JOINTS - 2


def test_links_folders_and_missing_files_are_refused(tmp_path: Path) -> None:
    real = _write(tmp_path, GOOD)
    link = tmp_path / "link.bvh"
    os.symlink(real, link)
    with pytest.raises(InputError, match="is a symbolic link"):
        read_motion(link)
    (tmp_path / "dir.bvh").mkdir()
    with pytest.raises(InputError, match="is not a regular file"):
        read_motion(tmp_path / "dir.bvh")
    with pytest.raises(InputError, match="no such file"):
        read_motion(tmp_path / "absent.bvh")


def test_oversized_file_is_refused_before_reading(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bvh, "MAX_BYTES", 100)
    with pytest.raises(InputError, match="more than the 100 a motion file may be"):
        read_motion(_write(tmp_path, GOOD))


# ------------------------------------------------------------------ DeepMimic clips
def test_deepmimic_clip_reads_onto_the_labelled_humanoid() -> None:
    from dynsurf.data.sample.clips import clip_path
    from dynsurf.data.sample.skeleton import SOLE_BELOW_ANKLE

    clip = read_motion(clip_path("walk"))
    sk = clip.skeleton
    assert clip.name == "walk" and sk.num_joints == 15
    assert sk.labelled()["hips"] == 0 and "left_lower_leg" in sk.labelled()
    assert clip.fps == pytest.approx(30.0, rel=1e-3)
    assert clip.foot_ground == SOLE_BELOW_ANKLE
    _, p = forward_kinematics(sk, clip.poses)
    ankles = [sk.labelled()["left_foot"], sk.labelled()["right_foot"]]
    # the ankles stand at their sole height above the floor in the rest pose and walk on it
    assert sk.rest_positions()[ankles, 1].min() == pytest.approx(SOLE_BELOW_ANKLE)
    assert abs(p[:, ankles, 1].min() - SOLE_BELOW_ANKLE) < 0.01


@pytest.mark.parametrize("text, pattern", [
    ('{"Loop": "wrap", "Frames": [[0.1, 0, 0]]}', r"frame 0: expected 44 numbers per frame"),
    ('{"Loop": "wrap"', r"not a readable humanoid motion clip"),
    ('{"Loop": "sometimes", "Frames": []}', r"Loop must be 'wrap' or 'none'"),
    # regressions of issue 16's probe: each was a traceback (RecursionError, ValueError) or
    # accepted (true as a frame's duration; a root at 1e308 m drove an infinite surface)
    ("[" * 100_000 + "]" * 100_000, r"nested too deeply"),
    ('[1, 2]', r"expected a JSON object with Loop and Frames"),
    ('{"Loop": "wrap", "Frames": {"a": 1}}', r"Frames must be a list of frames"),
    ('{"Loop": "wrap", "Frames": [["0.1"' + ", 0" * 43 + "]]}",
     r"frame 0: expected 44 numbers per frame"),
    ('{"Loop": "wrap", "Frames": [[true' + ", 0" * 43 + "]]}",
     r"frame 0: expected 44 numbers per frame"),
    ('{"Loop": "wrap", "Frames": [[' + "1" * 5000 + ", 0" * 43 + "]]}",
     r"not a readable humanoid motion clip"),
    ('{"Loop": "wrap", "Frames": [[0.1, 1' + "0" * 400 + ", 0" * 42 + "]]}",
     r"frame 0: a value is out of range"),
    ('{"Loop": "wrap", "Frames": [[0.1, 1e308' + ", 0" * 42 + "], [0.1" + ", 0" * 43 + "]]}",
     r"frame 0: a value is out of range"),
])
def test_malformed_deepmimic_clips_are_one_clear_error(tmp_path: Path, text: str,
                                                       pattern: str) -> None:
    p = _write(tmp_path, text, "humanoid3d_bad.txt")
    with pytest.raises(InputError, match=pattern) as e:
        read_motion(p)
    assert str(p) in str(e.value)
    link = tmp_path / "link.txt"
    os.symlink(p, link)
    with pytest.raises(InputError, match="is a symbolic link"):
        read_motion(link)


# ------------------------------------------------------------------ fuzz
_PIECES = ["{", "}", "ROOT", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "MOTION", "Frames:",
           "Frame", "Time:", "3", "6", "-1", "nan", "1e9", "0", "Xrotation", "\n", " ", "\xff"]


@pytest.mark.slow
@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.data())
def test_mutated_files_parse_or_give_one_input_error(tmp_path: Path, data: st.DataObject) -> None:
    """Any edit of a good file (cut, insert a keyword or number, delete a span) reads or is
    one InputError naming the file: never another exception, never a hang."""
    text = GOOD
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(text)))
        kind = data.draw(st.sampled_from(["cut", "insert", "delete"]))
        if kind == "cut":
            text = text[:i]
        elif kind == "insert":
            text = text[:i] + data.draw(st.sampled_from(_PIECES)) + text[i:]
        else:
            text = text[:i] + text[i + data.draw(st.integers(1, 12)):]
    p = tmp_path / "fuzz.bvh"
    p.write_bytes(text.encode("utf-8", "surrogateescape"))
    try:
        clip = read_motion(p)
    except InputError as e:
        assert str(e).startswith(f"{p}: ")
    else:
        assert clip.num_frames >= 1


def test_a_deepmimic_clip_is_opened_once_by_its_checked_reader(tmp_path: Path) -> None:
    """Regression (issue 16's probe): the clip was checked (a regular file, no link), then
    opened twice more by name to parse it, so a file swapped in between -- a link to
    anything -- was what got read. Now the checked bytes are what is parsed."""
    import sys

    from dynsurf.data.sample.clips import clip_path

    p = tmp_path / "humanoid3d_walk.txt"
    p.write_bytes(clip_path("walk").read_bytes())
    opened: list[str] = []
    watching = [True]

    def hook(event: str, args: tuple[object, ...]) -> None:
        if watching[0] and event == "open" and str(args[0]) == str(p):
            opened.append(event)

    sys.addaudithook(hook)  # hooks stay for the process: this one only counts while watching
    try:
        clip = read_motion(p)
    finally:
        watching[0] = False
    assert clip.num_frames > 2
    assert len(opened) == 1, f"the clip was opened {len(opened)} times"


def test_a_file_of_blank_lines_or_one_endless_line_is_refused_cheaply(tmp_path: Path) -> None:
    """Regression (issue 16's probe): 50 MB of newlines took 142 s and 850 MB (every line
    kept, each visited), so a 1 GB file would take most of an hour and some 17 GB; one long
    line was split into every token it holds. Now the lines are counted first and a line is
    split no further than it may hold."""
    blank = tmp_path / "blank.bvh"
    blank.write_bytes(b"\n" * bvh.MAX_LINES)  # MAX_LINES + 1 lines, the last one empty
    with pytest.raises(InputError, match=f"{bvh.MAX_LINES + 1} lines, more than the"):
        read_motion(blank)
    long_line = tmp_path / "long.bvh"
    long_line.write_text("HIERARCHY\n" + "ab " * 2_000_000 + "\n")
    with pytest.raises(InputError, match="line 2: unexpected 'ab'"):
        read_motion(long_line)
    wide = _write(tmp_path, GOOD.replace(GOOD_ROWS.splitlines()[0],
                                         GOOD_ROWS.splitlines()[0] + " 0" * 1_000_000))
    with pytest.raises(InputError, match="frame 0: more than 12 numbers"):
        read_motion(wide)
