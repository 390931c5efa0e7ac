"""Steering (docs/steering.md) on the real low-res sample character: its walk + run family
blended for a requested speed, the heading reached by the bounded yaw, entering from the
dance through the graph, leaving for a request, scripts with steer actions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dynsurf.bundle import load_character
from dynsurf.errors import InputError, InvalidValueError
from dynsurf.synth.drivers import script_frames
from dynsurf.synth.player import Player
from dynsurf.synth.root_motion import to_ground, wrap_angle
from dynsurf.synth.script import Action, parse_script
from dynsurf.synth.steer import WEIGHT_SECONDS, blend_speed, move_weights, speed_weights


@pytest.fixture(scope="module")
def character(sample_character):
    return load_character(sample_character)


@pytest.fixture(scope="module")
def family(character):
    fams = character.graph.families
    assert fams, "the sample's graph has a locomotion family"
    return fams[0]


def ground_speed(ch, frames, fps: float) -> np.ndarray:
    g = to_ground(np.array([f.position for f in frames]), ch.up_axis)
    return np.linalg.norm(np.diff(g, axis=0), axis=1) * fps


# ------------------------------------------------------------------ the pure parts


def test_speed_weights_bracket_the_request_and_hit_it_exactly():
    speeds, lengths = np.array([1.0, 2.0, 4.0]), np.array([36.0, 30.0, 20.0])
    for s in (1.0, 1.3, 2.0, 2.7, 4.0):
        w, side = speed_weights(speeds, lengths, s)
        assert side == 0 and w.sum() == pytest.approx(1.0) and (w >= 0).all()
        assert np.count_nonzero(w) <= 2
        assert blend_speed(speeds, lengths, w) == pytest.approx(s)
    w, side = speed_weights(speeds, lengths, 1.5)
    assert w[2] == 0 and 0 < w[1] < 1
    w, side = speed_weights(speeds, lengths, 0.2)
    assert side == -1 and w.tolist() == [1.0, 0.0, 0.0]
    w, side = speed_weights(speeds, lengths, 9.0)
    assert side == 1 and w.tolist() == [0.0, 0.0, 1.0]


def test_move_weights_is_bounded_and_stays_a_convex_combination():
    w, target = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.3, 0.7])
    steps = 0
    while not np.allclose(w, target):
        nxt = move_weights(w, target, 0.1)
        assert np.abs(nxt - w).max() <= 0.1 + 1e-12
        assert nxt.sum() == pytest.approx(1.0) and (nxt >= -1e-12).all()
        w, steps = nxt, steps + 1
    assert steps == 10  # the largest change (1.0) at 0.1 per step


# ------------------------------------------------------------------ the Player


def test_steer_tracks_the_requested_speed_inside_the_range(character, family):
    lo, hi = family.speed_range
    for speed in (lo + 0.3 * (hi - lo), lo + 0.6 * (hi - lo)):
        p = Player(character, motion=family.members[0])
        p.steer(speed, p.heading)
        frames = [p.step() for _ in range(int(5 * p.fps))]
        assert all(f.family == family.name for f in frames[1:])
        sp = ground_speed(character, frames[int(2 * p.fps):], p.fps)
        assert abs(sp.mean() - speed) <= 0.05 * speed
        assert not p.steer_notes


def test_a_speed_outside_the_range_is_clamped_and_said_once(character, family):
    lo, hi = family.speed_range
    p = Player(character, motion=family.members[0])
    p.steer(0.5 * lo, 0.0)
    p.steer(0.4 * lo, 0.0)
    frames = [p.step() for _ in range(int(4 * p.fps))]
    assert len(p.steer_notes) == 1 and "clamped" in p.steer_notes[0]
    sp = ground_speed(character, frames[int(2 * p.fps):], p.fps)
    assert abs(sp.mean() - lo) <= 0.05 * lo  # the slowest member's speed
    # only the slowest member's frames are mixed
    first = character.frame_offsets()[family.members[0]]
    last = first + character.frames(family.members[0])
    assert all(((f.mix_nodes >= first) & (f.mix_nodes < last)).all() for f in frames[40:])
    p.steer(2 * hi, 0.0)
    assert len(p.steer_notes) == 2 and "above" in p.steer_notes[1]


def test_heading_settles_within_five_degrees_in_a_second_and_a_half(character, family):
    p = Player(character, motion=family.members[0])
    speed = family.speed_range[0] * 1.2
    p.steer(speed, p.heading)
    for _ in range(30):
        p.step()
    goal = p.heading + 90.0
    p.steer(speed, goal)
    err = []
    for _ in range(int(3 * p.fps)):
        p.step()
        err.append(abs(math.degrees(wrap_angle(math.radians(p.heading - goal)))))
    err_a = np.array(err)
    settle = int(1.5 * p.fps)
    assert (err_a[settle:] <= 5.0).all()
    # the turn is bounded (at most 120 deg/s): one frame later it is still far off
    assert err_a[0] > 80.0
    # the character really travels the new way: displacement over the last second
    pos = [p.step().position for _ in range(int(p.fps))]
    d = to_ground(pos[-1] - pos[0], character.up_axis)
    travel = math.degrees(math.atan2(d[1], d[0]))
    assert abs(math.degrees(wrap_angle(math.radians(travel - goal)))) < 15.0


def test_steer_from_the_dance_goes_through_the_graph(character, family):
    p = Player(character, motion="dance_a")
    for _ in range(5):
        p.step()
    taken = p.transitions_taken
    p.steer(family.speed_range[0] * 1.5, 0.0)
    frames = [p.step() for _ in range(int(4 * p.fps))]
    first = next(i for i, f in enumerate(frames) if f.family)
    before = frames[:first]
    # a transition out of the dance was blended (no cut), then the family took over
    assert p.transitions_taken > taken
    assert any(f.state == "blend" and f.source_motion == "dance_a" for f in before)
    assert frames[first - 1].motion in family.members
    assert all(f.family == family.name for f in frames[first:])
    step = np.linalg.norm(np.diff([f.position for f in frames], axis=0), axis=1)
    captured = max(float(np.linalg.norm(np.diff(character.roots[m], axis=0), axis=1).max())
                   for m in character.motions)
    assert step.max() <= 1.5 * captured


def test_speed_changes_do_not_pop(character, family):
    """Frame-to-frame vertex acceleration while the weights swing walk -> run -> walk stays
    within the capture's own (played unsteered)."""

    def accel(frames):
        v = np.array([f.vertices for f in frames], np.float64)
        return float(np.linalg.norm(np.diff(v, n=2, axis=0), axis=2).max())

    captured = 0.0
    for m in family.members:
        p = Player(character, motion=m)
        captured = max(captured, accel([p.step() for _ in range(int(3 * p.fps))]))
    lo, hi = family.speed_range
    p = Player(character, motion=family.members[0])
    frames = []
    for s in (lo, hi, lo):
        p.steer(s, 0.0)
        frames += [p.step() for _ in range(int(1.5 * p.fps))]
    assert accel(frames) <= 1.5 * captured
    # the weights cross at the bounded rate: the fastest member's share of the mix per frame
    hi_first = character.frame_offsets()[family.members[-1]]
    hi_last = hi_first + character.frames(family.members[-1])
    share = np.array([f.mix_weights[(f.mix_nodes >= hi_first) & (f.mix_nodes < hi_last)].sum()
                      for f in frames])
    assert share.max() == pytest.approx(1.0) and share[-1] == pytest.approx(0.0)
    assert np.abs(np.diff(share)).max() <= 1.0 / (WEIGHT_SECONDS * p.fps) + 1e-9


def test_steered_frames_are_the_decode_mix_of_their_captured_frames(character, family):
    p = Player(character, motion=family.members[0])
    lo, hi = family.speed_range
    p.steer(0.5 * (lo + hi), 30.0)
    frames = [p.step() for _ in range(40)]
    f = frames[-1]
    assert 2 <= len(f.mix_nodes) <= 4 and f.mix_weights.sum() == pytest.approx(1.0)
    members = {character.graph.motion_of(int(n)) for n in f.mix_nodes}
    assert members == set(family.members)
    from dynsurf.synth.root_motion import RootState

    centred = character.codec.decode_mix(character.all_latents()[f.mix_nodes], f.mix_weights)
    placed = RootState(character.up_axis, f.position, f.yaw).place(centred)
    np.testing.assert_allclose(f.vertices, placed, atol=1e-5)


def test_a_request_leaves_the_family_through_one_hot_weights(character, family):
    p = Player(character, motion=family.members[0])
    lo, hi = family.speed_range
    p.steer(0.5 * (lo + hi), 0.0)
    for _ in range(30):
        p.step()
    p.request("jump")
    frames = [p.step() for _ in range(int(4 * p.fps))]
    last = max(i for i, f in enumerate(frames) if f.family)
    # the last family frames mix one member only, and within WEIGHT_SECONDS
    assert last <= WEIGHT_SECONDS * p.fps + 1
    assert len({character.graph.motion_of(int(n)) for n in frames[last].mix_nodes}) == 1
    assert not p.steering and frames[-1].motion == "jump"


def test_stop_on_the_sample_slows_to_the_walk(character, family):
    """The sample has no motion that stands still, so stop() ends at the slowest member."""
    p = Player(character, motion=family.members[0])
    assert p.rest_motion() is None
    p.steer(family.speed_range[1], 0.0)
    for _ in range(30):
        p.step()
    p.stop()
    frames = [p.step() for _ in range(int(3 * p.fps))]
    sp = ground_speed(character, frames[int(1.5 * p.fps):], p.fps)
    assert abs(sp.mean() - family.speed_range[0]) <= 0.05 * family.speed_range[0]
    assert frames[-1].motion == family.members[0] and p.steering


def test_steer_refuses_bad_values_and_characters_without_families(sample_character):
    ch = load_character(sample_character)
    p = Player(ch)
    for speed, heading in ((-1.0, 0.0), (math.nan, 0.0), (1.0, math.inf)):
        with pytest.raises(InvalidValueError):
            p.steer(speed, heading)
    ch.graph.families = []
    with pytest.raises(InputError, match="no motion family"):
        Player(ch).steer(1.0, 0.0)


# ------------------------------------------------------------------ scripts


def test_script_steer_actions_parse():
    acts = parse_script("walk 1s, steer 1.5 90 4s, steer 2 -45 30f, stop 500ms",
                        ["walk", "run"])
    assert acts[1] == Action("", seconds=4.0, kind="steer", speed=1.5, heading=90.0)
    assert acts[2] == Action("", frames=30, kind="steer", speed=2.0, heading=-45.0)
    assert acts[3] == Action("", seconds=0.5, kind="stop")
    for bad in ("steer 1.5 4s", "steer 1.5 90", "stop", "steer x 90 2s", "steer 1 90 0s"):
        with pytest.raises(InputError, match="script action 1"):
            parse_script(bad, ["walk"])
    # a motion called "stop" keeps its name
    assert parse_script("stop 2s", ["stop"])[0] == Action("stop", seconds=2.0)


def test_script_headings_are_relative_to_the_start(character, family):
    p = Player(character, motion="dance_a")
    base = p.heading
    lo = family.speed_range[0]
    acts = parse_script(f"steer {1.3 * lo:.3f} 90 5s", character.motions)
    frames = list(script_frames(p, acts))
    assert len(frames) == round(5 * p.fps)
    assert abs(math.degrees(wrap_angle(math.radians(p.heading - (base + 90.0))))) < 5.0


def test_steering_at_sixty_fps_keeps_the_speed_and_obeys_at_once(character, family):
    lo, hi = family.speed_range
    speed = 0.5 * (lo + hi)
    p = Player(character, fps=60.0, motion=family.members[0])
    p.step()
    p.step()  # the next key is already generated as the interpolation partner
    p.steer(speed, p.heading)
    nxt = p.step()
    assert nxt.family == family.name  # the request shaped the very next output frame
    frames = [p.step() for _ in range(int(5 * p.fps))]
    sp = ground_speed(character, frames[int(2 * p.fps):], p.fps)
    assert abs(sp.mean() - speed) <= 0.05 * speed


def test_following_a_path_after_steering_leaves_the_family(character, family):
    p = Player(character, motion=family.members[0])
    p.steer(0.5 * sum(family.speed_range), 45.0)
    for _ in range(30):
        p.step()
    start = to_ground(p.position, character.up_axis)
    p.follow(np.array([start, start + [3.0, 0.0]]), motion=family.members[0])
    for _ in range(int(8 * p.fps)):
        p.step()
        if p.path_done:
            break
    assert p.path_done and not p.steering


def test_steering_again_while_leaving_drops_the_request(character, family):
    p = Player(character, motion=family.members[0])
    lo = family.speed_range[0]
    p.steer(1.05 * lo, 0.0)
    for _ in range(30):
        p.step()
    p.request("jump")
    p.step()
    p.steer(1.05 * lo, 0.0)  # before the weights went one-hot: jump is no longer wanted
    frames = [p.step() for _ in range(30)]
    assert all(f.family == family.name for f in frames)
    assert p.current_motion == family.members[0]
    # leaving for a path in the current motion (no new request) must not resume the jump
    start = to_ground(p.position, character.up_axis)
    p.follow(np.array([start, start + [4.0, 0.0]]), motion=family.members[0])
    frames = [p.step() for _ in range(int(3 * p.fps))]
    assert "jump" not in {f.motion for f in frames}


def test_a_clamped_speed_is_said_once_per_character_when_a_script_replays(
        sample_character, family, capsys):
    """Regression (issue 16's probe): a render plays its script twice (the camera survey,
    then the frames) and the clamped-speed warning was printed twice, since a Character is
    unhashable and the once-only record could not key it."""
    character = load_character(sample_character)  # its own: nothing said for it yet
    lo, _ = family.speed_range
    acts = parse_script(f"steer {0.5 * lo:.3f} 0 1s", character.motions)
    capsys.readouterr()
    for _ in range(2):
        list(script_frames(Player(character, motion=family.members[0]), acts))
    err = capsys.readouterr().err
    assert err.count("clamped") == 1, err
