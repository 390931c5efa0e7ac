"""Driving a rigged character with a motion file, end to end on a tiny character: a tube
body built around the DeepMimic humanoid's bones (rigidly skinned to them, an honest rig,
not a stand-in), its feet on the ground, the driven motion appended to a dataset like a
captured one, and the `drive` verb's errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.data.dataset import Dataset
from dynsurf.data.sample.clips import clip_path
from dynsurf.errors import InputError, TopologyMismatchError
from dynsurf.rig.drive import add_driven_motion, drive_rig, foot_ground, rig_of
from dynsurf.rig.motion_files import read_motion
from dynsurf.rig.motion_files.deepmimic import humanoid_skeleton
from dynsurf.rig.retarget import retarget
from dynsurf.rig.rig import Rig
from dynsurf.rig.skeleton import Skeleton, SkinWeights

RING = 6


def tube_body(sk: Skeleton, radius: float = 0.04) -> tuple[np.ndarray, np.ndarray,
                                                          SkinWeights]:
    """A closed-ring tube around every bone (parent -> child) of `sk`'s rest pose, each
    skinned rigidly to the bone's parent joint: vertices `(N, 3)`, faces `(F, 3)`."""
    rest = sk.rest_positions()
    verts, faces, joint = [], [], []
    for c in range(1, sk.num_joints):
        p = int(sk.parents[c])
        a, b = rest[p], rest[c]
        d = (b - a) / max(np.linalg.norm(b - a), 1e-9)
        e1 = np.cross(d, [1.0, 0, 0] if abs(d[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(d, e1)
        base = len(verts)
        for s in (0.1, 0.9):
            for k in range(RING):
                ang = 2 * np.pi * k / RING
                verts.append(a + s * (b - a) + radius * (np.cos(ang) * e1 + np.sin(ang) * e2))
                joint.append(p)
        for k in range(RING):
            i0, i1 = base + k, base + (k + 1) % RING
            faces += [[i0, i1, i0 + RING], [i1, i1 + RING, i0 + RING]]
    idx = np.array(joint, np.int32)[:, None]
    return (np.array(verts, np.float32), np.array(faces, np.int32),
            SkinWeights(idx, np.ones_like(idx, np.float32)))


@pytest.fixture(scope="module")
def tube() -> tuple[Rig, np.ndarray]:
    """A rig of the humanoid with the walk as its one captured motion, and its faces."""
    sk = humanoid_skeleton()
    verts, faces, skin = tube_body(sk)
    walk = read_motion(clip_path("walk"))
    captured = retarget(walk, sk, fps=30.0)
    return Rig(sk, skin, verts, {"walk": captured}, None,
               {"fps": 30.0, "up_axis": "y", "units": "m"}), faces


def test_drive_gives_the_rigs_surface_of_the_retargeted_clip(tube: tuple[Rig, np.ndarray]
                                                             ) -> None:
    rig, _ = tube
    clip = read_motion(clip_path("jump"))
    driven = drive_rig(rig, clip, fps=30.0, up_axis="y")
    T = driven.poses.num_frames
    assert driven.vertices.shape == (T, rig.num_vertices, 3)
    assert driven.vertices.dtype == np.float32
    assert abs(T - clip.duration * 30.0) <= 1.5
    np.testing.assert_allclose(driven.vertices, rig.pose_surface(driven.poses), atol=1e-5)
    # on the ground: never below the captured floor, standing on it at the start, and off
    # it at the top of the jump
    floor = rig.skinning(rig.motions["walk"])[..., 1].min()
    low = driven.vertices[..., 1].min(axis=1)
    assert low.min() >= floor - 1e-5
    assert abs(low[0] - floor) < 0.01
    assert low.max() > floor + 0.1


def test_foot_ground_is_where_the_captured_feet_stand(tube: tuple[Rig, np.ndarray]) -> None:
    rig, _ = tube
    from dynsurf.rig.skeleton import forward_kinematics

    _, p = forward_kinematics(rig.skeleton, rig.motions["walk"])
    feet = [rig.skeleton.labelled()[f] for f in ("left_foot", "right_foot")]
    assert foot_ground(rig, "y") == pytest.approx(p[:, feet, 1].min())


def _dataset(path: Path, rig: Rig, faces: np.ndarray, fps: float = 30.0) -> Path:
    with Dataset.build(path, faces, rig.num_vertices, fps=fps) as ds:
        v = rig.skinning(rig.motions["walk"])
        root = v.mean(axis=1)
        ds.append_motion("walk", v - root[:, None], root)
    return path


def test_added_motion_reads_back_like_a_captured_one(tube: tuple[Rig, np.ndarray],
                                                     tmp_path: Path) -> None:
    rig, faces = tube
    ds_path = _dataset(tmp_path / "ds", rig, faces)
    driven = drive_rig(rig, read_motion(clip_path("spin")), fps=30.0, up_axis="y")
    add_driven_motion(ds_path, "spin", driven, faces)
    ds = Dataset.open(ds_path)
    assert ds.motion_names == ["walk", "spin"]
    m = ds.motion("spin")
    np.testing.assert_allclose(m.vertices + m.root[:, None], driven.vertices, atol=1e-5)
    np.testing.assert_allclose(m.vertices.mean(axis=1), 0.0, atol=1e-5)  # centred
    assert ds.motion_meta("spin").extra["driven"]["clip"] == "spin"
    before = (ds_path / "dataset.json").read_bytes()
    with pytest.raises(InputError, match="already has a motion named 'spin'"):
        add_driven_motion(ds_path, "spin", driven, faces)
    with pytest.raises(TopologyMismatchError):
        add_driven_motion(ds_path, "other", driven, faces[::-1])
    assert (ds_path / "dataset.json").read_bytes() == before  # nothing changed


def test_add_refuses_another_frame_rate(tube: tuple[Rig, np.ndarray], tmp_path: Path) -> None:
    rig, faces = tube
    ds_path = _dataset(tmp_path / "ds", rig, faces, fps=25.0)
    driven = drive_rig(rig, read_motion(clip_path("walk")), fps=30.0, up_axis="y")
    with pytest.raises(InputError, match="plays at 30 fps, dataset .* at 25"):
        add_driven_motion(ds_path, "walk2", driven, faces)


def test_a_character_without_a_rig_is_one_clear_error() -> None:
    with pytest.raises(InputError, match="has no rig: fit one with `dynsurf rig"):
        rig_of(object())


@pytest.mark.slow
def test_drive_verb_refuses_bad_requests_with_one_clear_error(tmp_path: Path) -> None:
    from tests._artifacts import build_artifacts

    art = build_artifacts(tmp_path / "a")
    walk = str(clip_path("walk"))
    runner = CliRunner()
    cases = [
        ([str(art.character), walk], "nothing to do: give -o OUTPUT"),
        ([str(art.character), walk, "--export", str(tmp_path / "x.npz"), "--name", "w"],
         "--name needs --add-to"),
        ([str(art.character), str(tmp_path / "m.fbx"), "--export", str(tmp_path / "x.npz")],
         "unknown motion file type '.fbx'"),
        ([str(art.character), walk, "--add-to", str(tmp_path / "nowhere")],
         "no dataset at"),
        ([str(art.character), walk, "--export", str(tmp_path / "x.npz")],
         "the character has no rig"),
        # regression (issue 16's probe): an empty --name was replaced by the file's name
        ([str(art.character), walk, "--add-to", str(art.dataset), "--name", ""],
         "invalid motion name ''"),
    ]
    for args, message in cases:
        res = runner.invoke(app, ["drive", *args])
        assert isinstance(res.exception, InputError), (args, res.output, res.exception)
        assert message in str(res.exception), (args, str(res.exception))
    assert not (tmp_path / "x.npz").exists()


@pytest.mark.slow
def test_drive_verb_renders_exports_and_adds_on_a_rigged_bundle(low_res_sample: Path,
                                                                 tmp_path: Path) -> None:
    """The whole path through the CLI on the low-resolution sample: train, graph, rig from
    geometry alone, bundle with the rig, then drive it with a clip it never saw, rendered,
    exported and appended to (a copy of) the dataset."""
    import shutil

    from dynsurf.bundle import load_character

    ds = tmp_path / "ds"
    shutil.copytree(low_res_sample, ds)
    runner = CliRunner()

    def ok(*args: str) -> None:
        res = runner.invoke(app, list(args))
        assert res.exit_code == 0, (args, res.output, res.exception)

    t = str(tmp_path)
    ok("train", str(ds), "-o", f"{t}/model", "--codec", "pca", "--latent", "16")
    ok("graph", f"{t}/model", "-o", f"{t}/graph")
    ok("rig", f"{t}/model", "-o", f"{t}/rig")
    ok("bundle", f"{t}/model", f"{t}/graph", "--rig", f"{t}/rig", "-o", f"{t}/c.character")
    ok("drive", f"{t}/c.character", str(clip_path("kick")), "-o", f"{t}/kick.gif", "--size",
       "64x48", "--export", f"{t}/kick.npz", "--add-to", str(ds), "--name", "kick")
    ch = load_character(tmp_path / "c.character")
    with np.load(tmp_path / "kick.npz") as z:
        exported = z["vertices"]
    assert exported.shape[1:] == (ch.num_vertices, 3)
    m = Dataset.open(ds).motion("kick")
    np.testing.assert_allclose(m.vertices + m.root[:, None], exported, atol=1e-4)
    assert (tmp_path / "kick.gif").stat().st_size > 0
    assert Dataset.open(ds).motion_names[-1] == "kick"  # one more motion, like a captured one
    # ... and it goes down the pipeline like one: the graph links it, the Player, the viewer
    # and the web page get it as one more motion
    ok("train", str(ds), "-o", f"{t}/model2", "--codec", "pca", "--latent", "16")
    ok("graph", f"{t}/model2", "-o", f"{t}/graph2")
    ok("bundle", f"{t}/model2", f"{t}/graph2", "-o", f"{t}/c2.character")
    ok("web", f"{t}/c2.character", "-o", f"{t}/site")
    ch2 = load_character(tmp_path / "c2.character")
    assert ch2.motions[-1] == "kick"
    walk0 = ch2.frame_offsets()["walk"]
    assert ch2.graph.transition(walk0, "kick"), "no way from the walk into the driven motion"
    import json

    site_motions = [m["name"] for m in json.loads(
        (tmp_path / "site" / "character" / "character.json").read_text())["motions"]]
    assert site_motions == ch2.motions
