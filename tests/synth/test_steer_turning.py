"""Turning members (docs/steering.md "Turning members"): the sample's derived turning clips,
their detection into the locomotion family with their turn rates, the (speed, turn rate)
weights, and a Player that turns by blending them (zero weight going straight), without a
pop, while families without turning members behave exactly as before. And stopping: with the
sample's derived `stand` clip, stop() ends standing still without a pop."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from dynsurf.data.sample.clips import GRAVITY, STAND_SECONDS, TURN_DEG_S, load_motion
from dynsurf.graph.families import TURN_MEMBER_DEG_S
from dynsurf.synth.player import Player
from dynsurf.synth.root_motion import to_ground, wrap_angle, yaw_matrix
from dynsurf.synth.steer import (
    TURN_DEADBAND_DEG_S,
    FamilySteer,
    parametric_weights,
    speed_weights,
)

TURNING_CLIPS = "walk,run,walk_left,walk_right,stand"


@pytest.fixture(scope="module")
def turning_character(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The low-res sample with the walk's turning clips -> PCA codec -> graph -> bundle."""
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.data.sample.generate import build_sample
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model
    root = tmp_path_factory.mktemp("turning")
    ds = build_sample(root / "sample", clips=TURNING_CLIPS, resolution="low")
    (root / "dataset.txt").write_text(str(ds))
    model = train_model(ds, root / "model", codec_name="pca",
                        config=FitConfig(latent_dim=32, seed=0))
    graph = save_graph(build_graph(open_input(model)).graph, root / "graph")
    return build_bundle(model, graph, root / "turning.character")


@pytest.fixture(scope="module")
def ch(turning_character):
    from dynsurf.bundle import load_character

    return load_character(turning_character)


def member_weights(ch, frame) -> dict[str, float]:
    off = ch.frame_offsets()
    out: dict[str, float] = {}
    for n, w in zip(frame.mix_nodes, frame.mix_weights, strict=True):
        m = next(m for m in ch.motions if off[m] <= n < off[m] + ch.frames(m))
        out[m] = out.get(m, 0.0) + float(w)
    return out


# ------------------------------------------------------------------ no character needed


def test_turning_clip_is_the_walk_yawed_and_leaning_into_the_turn():
    walk, left = load_motion("walk", 30.0), load_motion("walk_left", 30.0)
    right = load_motion("walk_right", 30.0)
    T = len(walk)
    assert len(left) == T + 1 and left.loop == "none"
    # the root orientation turns at the given rate: frame T faces TURN_DEG_S * T / fps further
    fwd = np.einsum("tij,j->ti", left.rotations[:, 0], [1.0, 0.0, 0.0])
    heading = np.degrees(np.unwrap(np.arctan2(-fwd[:, 2], fwd[:, 0])))
    assert heading[-1] - heading[0] == pytest.approx(TURN_DEG_S * T / 30.0, abs=1.0)
    # the limbs are the walk's; the path curves left (towards -Z), the right turn mirrors it
    np.testing.assert_allclose(left.rotations[:T, 1:], walk.rotations[:, 1:])
    assert left.root_pos[-1, 2] < -0.1 < 0.1 < right.root_pos[-1, 2]
    # the same ground speed as the walk, and the lean atan(v omega / g) into the turn
    step = np.linalg.norm(np.diff(left.root_pos[:, [0, 2]], axis=0), axis=1)
    v = float(np.linalg.norm(walk.cycle_travel[[0, 2]])) * 30.0 / T
    assert step.sum() * 30.0 / T == pytest.approx(v, rel=0.02)
    assert left.lean_deg == pytest.approx(-math.degrees(math.atan(v * math.radians(TURN_DEG_S)
                                                                   / GRAVITY)))
    assert right.lean_deg == pytest.approx(-left.lean_deg)


def test_parametric_weights_blend_turning_members_only_for_a_turn():
    speeds = np.array([1.0, 1.01, 1.01, 4.0])
    turns = np.array([0.0, 45.0, -45.0, -2.0])
    lengths = np.array([37.0, 38.0, 38.0, 23.0])
    straight = [0, 3]
    for s in (0.5, 1.0, 2.0, 4.5):
        w, side = parametric_weights(speeds, turns, lengths, s, 0.5 * TURN_DEADBAND_DEG_S)
        ws, side_s = speed_weights(speeds[straight], lengths[straight], s)
        np.testing.assert_array_equal(w[straight], ws)
        assert side == side_s and w[1] == w[2] == 0.0
    for s, r in ((1.5, 20.0), (2.0, -30.0), (1.2, 40.0)):
        w, _ = parametric_weights(speeds, turns, lengths, s, r)
        assert w.sum() == pytest.approx(1.0) and (w >= 0).all()
        u = w * lengths / (w * lengths).sum()  # share of the cycle time
        assert (u * speeds).sum() == pytest.approx(s, rel=1e-9)  # the blend's mean speed
        reach = r - math.copysign(TURN_DEADBAND_DEG_S, r)
        assert (u * turns).sum() == pytest.approx(reach + u[3] * -2.0, abs=1e-9)
        assert w[1 if r > 0 else 2] > 0 and w[2 if r > 0 else 1] == 0.0
    # more turn than the member has: all of its time share, the rest made up for the speed
    w, _ = parametric_weights(speeds, turns, lengths, 1.0, 200.0)
    assert w[1] == pytest.approx(1.0)


def test_turning_cycle_finds_the_period_of_a_body_that_turns_as_it_goes():
    from dynsurf.graph.family_detect import turn_back, turning_cycle

    rng = np.random.default_rng(0)
    base = rng.normal(size=(40, 3))
    wobble = rng.normal(size=(40, 3))
    fps, period, omega = 30.0, 25, math.radians(40.0)  # 40 deg/s, a 25-frame "gait"
    frames = np.stack([
        (base + 0.3 * math.sin(2 * math.pi * t / period) * wobble)
        @ yaw_matrix(omega * t / fps, "y").T for t in range(40)])
    (start, end), cost = turning_cycle(frames, "y", 0.0, 1.0, fps)
    assert end - start == period and cost < 1e-9
    # turned back by the heading reached, the cycle's frames face alike: frame end matches start
    back = turn_back(frames, (start, end + 1), 40.0, fps, "y")
    np.testing.assert_allclose(back[-1], back[0], atol=1e-9)
    assert turning_cycle(frames[:2], "y", 0.0, 1.0, fps) is None


def test_the_stand_clip_holds_a_captured_stance_still():
    jump, stand = load_motion("jump", 30.0), load_motion("stand", 30.0)
    assert len(stand) == round(STAND_SECONDS * 30.0) and stand.loop == "wrap"
    np.testing.assert_array_equal(stand.rotations, np.repeat(jump.rotations[:1], len(stand), 0))
    assert np.ptp(stand.root_pos, axis=0).max() == 0.0


# ------------------------------------------------------------------ on the turning sample

slow = pytest.mark.slow


@slow
def test_family_detection_takes_the_turning_clips_with_their_turn_rates(ch):
    fam = ch.graph.families[0]
    assert set(fam.members) == {"walk", "run", "walk_left", "walk_right"}
    assert fam.reference == "walk" and fam.straight == ("walk", "run")
    assert fam.turn("walk_left") == pytest.approx(TURN_DEG_S, abs=1.0)
    assert fam.turn("walk_right") == pytest.approx(-TURN_DEG_S, abs=1.0)
    assert abs(fam.turn("walk")) < TURN_MEMBER_DEG_S and fam.turning("walk_left")
    # the turning cycle is the whole gait cycle (found up to the yaw), the speed the walk's
    assert fam.cycle("walk_left") == (0, ch.frames("walk_left") - 1)
    assert fam.speed("walk_left") == pytest.approx(fam.speed("walk"), rel=0.02)
    assert fam.speed_range == (fam.speed("walk"), fam.speed("run"))


@slow
def test_a_turn_request_blends_the_turning_member_and_straight_blends_none(ch):
    fam = ch.graph.families[0]
    p = Player(ch, motion="walk")
    speed = 1.3
    p.steer(speed, p.heading)
    straight = [p.step() for _ in range(int(2 * p.fps))]
    goal = p.heading + 90.0
    p.steer(speed, goal)
    turn, err = [], []
    for _ in range(int(3 * p.fps)):
        turn.append(p.step())
        err.append(abs(math.degrees(wrap_angle(math.radians(p.heading - goal)))))
    # going straight: the turning members never take weight, nothing is turned back
    for f in straight[int(p.fps):]:
        w = member_weights(ch, f)
        assert w.get("walk_left", 0.0) == w.get("walk_right", 0.0) == 0.0
        assert not np.any(f.mix_yaws)
    # turning left: the left member carries most of the blend early in the turn, never the
    # right one; its frames are turned back
    left = [member_weights(ch, f).get("walk_left", 0.0) for f in turn]
    assert max(left) > 0.5
    assert all(member_weights(ch, f).get("walk_right", 0.0) == 0.0 for f in turn)
    assert any(np.any(f.mix_yaws) for f in turn)
    # the settle figure still holds, and once settled the turning weight is gone again
    err_a = np.array(err)
    assert (err_a[int(1.5 * p.fps):] <= 5.0).all()
    assert left[-1] == 0.0
    # and the speed is kept through the turn (mean over the turn's second second)
    pos = to_ground(np.array([f.position for f in turn]), ch.up_axis)
    sp = np.linalg.norm(np.diff(pos, axis=0), axis=1) * p.fps
    assert abs(sp[int(p.fps):int(2 * p.fps)].mean() - speed) <= 0.1 * speed
    assert fam.name == turn[-1].family


@slow
def test_turned_back_frames_are_the_decoded_groups_turned_by_their_yaw(ch):
    p = Player(ch, motion="walk")
    p.steer(1.3, p.heading + 90.0)
    frames = [p.step() for _ in range(int(1.5 * p.fps))]
    f = next(f for f in frames if len(set(f.mix_yaws.tolist())) >= 2)
    want = np.zeros((ch.num_vertices, 3))
    for g in dict.fromkeys(f.mix_yaws.tolist()):
        sel = f.mix_yaws == g
        wg = f.mix_weights[sel].sum()
        part = ch.codec.decode_mix(ch.all_latents()[f.mix_nodes[sel]], f.mix_weights[sel] / wg)
        want += wg * np.asarray(part, np.float64).reshape(-1, 3) @ yaw_matrix(g, ch.up_axis).T
    world = want @ yaw_matrix(f.yaw, ch.up_axis).T + f.position
    np.testing.assert_allclose(f.vertices, world, atol=1e-4)


@slow
def test_turning_by_blending_does_not_pop_and_leaving_on_a_turning_member_neither(ch):
    def accel(frames):
        v = np.array([f.vertices for f in frames], np.float64)
        return float(np.linalg.norm(np.diff(v, n=2, axis=0), axis=2).max())

    captured = max(accel([q.step() for _ in range(60)])
                   for q in (Player(ch, motion="walk"), Player(ch, motion="run")))
    p = Player(ch, motion="walk")
    h = p.heading
    frames = []
    for speed, turn, secs in ((1.3, 0, 1.0), (1.3, 90, 1.5), (2.5, -60, 1.5), (1.2, 120, 0.5)):
        p.steer(speed, h + turn)
        frames += [p.step() for _ in range(int(secs * p.fps))]
    assert member_weights(ch, frames[-1]).get("walk_left", 0.0) > 0.5
    p.request("walk_left")  # leaves the family on the turning member: the yaw takes its turn
    frames += [p.step() for _ in range(int(1.5 * p.fps))]
    assert not p.steering
    assert accel(frames) <= 1.5 * captured


@slow
def test_families_without_turning_members_give_the_same_keys_with_turn_requests(
        sample_character):
    from dynsurf.bundle import load_character

    ch = load_character(sample_character)
    fam = ch.graph.families[0]
    assert not any(fam.turning(m) for m in fam.members)
    p = Player(ch, motion=fam.members[0])

    def run(turn: float | None):
        fs = FamilySteer(fam, ch.frame_offsets(), p._vel, p._height, p._heading_of,
                         p.source_fps, ch.up_axis)
        fs.start(fam.members[0], fam.cycles[0][0])
        fs.set_speed(2.0)
        keys = []
        for _ in range(40):
            if turn is not None:
                fs.set_turn(turn)
            keys.append(fs.key())
        return keys

    for a, b in zip(run(None), run(90.0), strict=True):
        assert a.mix == b.mix and a.turn == b.turn == 0.0 and not any(b.yaws)
        np.testing.assert_array_equal(a.velocity, b.velocity)


@slow
def test_stop_ends_standing_still_through_the_graph_without_a_pop(ch):
    p = Player(ch, motion="walk")
    assert p.rest_motion() == "stand"
    h = p.heading
    p.steer(2.0, h + 45.0)
    before = [p.step() for _ in range(int(2 * p.fps))]
    p.stop()
    after = [p.step() for _ in range(int(3 * p.fps))]
    pos = to_ground(np.array([f.position for f in after]), ch.up_axis)
    sp = np.linalg.norm(np.diff(pos, axis=0), axis=1) * p.fps  # (T - 1,) units/s
    stopped = int(1.5 * p.fps)
    assert (sp[stopped:] < 1e-6).all() and after[-1].motion == "stand" and not p.steering
    assert {f.motion for f in after} <= {"walk", "run", "walk_left", "walk_right", "stand"}

    def accel(frames):
        v = np.array([f.vertices for f in frames], np.float64)
        return float(np.linalg.norm(np.diff(v, n=2, axis=0), axis=2).max())

    captured = max(accel([q.step() for _ in range(60)])
                   for q in (Player(ch, motion="walk"), Player(ch, motion="run")))
    assert accel(before[-2:] + after) <= 1.5 * captured


@slow
def test_declared_families_take_turning_members_and_need_a_straight_one(turning_character, ch):
    from dynsurf.data.dataset import Dataset
    from dynsurf.errors import InputError
    from dynsurf.graph.family_detect import FamilySource, detect_families

    ds = Dataset.open((turning_character.parent / "dataset.txt").read_text())
    src = FamilySource(list(ds.motion_names), [s.frames for s in ds.meta.motions], ds.fps,
                       ds.meta.up_axis, lambda m: ds.motion(m).vertices,
                       {m: ds.motion(m).root for m in ds.motion_names}, ds.num_vertices)
    g = ch.graph
    (fam,) = detect_families(src, g.edges, g.meta, {"turn": ["walk_left", "walk"]})
    assert fam.declared and fam.members[0] == "walk" and fam.reference == "walk"
    assert fam.turning("walk_left") and fam.straight == ("walk",)
    with pytest.raises(InputError, match="every member turns"):
        detect_families(src, g.edges, g.meta, {"turn": ["walk_left", "walk_right"]})
