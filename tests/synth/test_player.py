"""The Player on a real (PCA, low-res sample) character: loops, requests, blends, root
motion, path following, 60 fps upsampling."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.bundle import load_character
from dynsurf.errors import InputError
from dynsurf.synth.blend import blend_frames, plan_edge
from dynsurf.synth.player import Player
from dynsurf.synth.root_motion import yaw_matrix


@pytest.fixture(scope="module")
def character(sample_character):
    return load_character(sample_character)


def centred(ch, frame) -> np.ndarray:
    """Undo the world placement of a frame."""
    return (frame.vertices - frame.position.astype(np.float32)) @ yaw_matrix(
        frame.yaw, ch.up_axis).astype(np.float32)


@pytest.mark.parametrize("motion", ["walk", "run", "jump", "dance_a"])
def test_without_request_a_motion_loops_forever(character, motion):
    p = Player(character, motion=motion)
    frames = [p.step() for _ in range(3 * character.frames(motion) + 5)]
    assert {f.motion for f in frames} == {motion}
    starts = sum(1 for a, b in zip(frames, frames[1:], strict=False)
                 if a.state == "play" and b.state == "blend")
    assert starts >= 2  # it came round through its loop more than once


def test_request_moves_at_once_and_blends_into_the_target(character):
    g = character.graph
    p = Player(character, motion="walk")
    for _ in range(5):
        before = p.step()
    p.request("run")
    route = g.transition(before.node, "run")
    nxt = p.step()
    # the very next frame follows the first edge of the cheapest route (latency <= 1 frame)
    first = route[0]
    if first.kind == "step":
        assert nxt.state == "play" and nxt.node == first.dst
    else:
        assert nxt.state == "blend" and nxt.target_motion == "run"
    states = [before.state, nxt.state]
    frames = [nxt]
    for _ in range(80):
        frames.append(p.step())
        states.append(frames[-1].state)
        if frames[-1].motion == "run" and frames[-1].state == "play":
            break
    collapsed = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    assert collapsed[:2] == ["play", "blend"] and collapsed[-1] == "play"
    assert frames[-1].motion == "run"
    blend = [f for f in frames if f.state == "blend" and f.source_motion != "run"]
    assert blend and all(f.target_motion == "run" for f in blend)
    w = [f.blend_weight for f in blend]
    assert np.all(np.diff(w) > 0) and 0 < w[0] < 0.5 and w[-1] == 1.0
    with pytest.raises(InputError, match="unknown motion 'swim'.*walk, run, jump, dance_a"):
        p.request("swim")


def test_blend_frames_are_decoded_interpolations_along_the_warp(character):
    g = character.graph
    p = Player(character, motion="walk", heading_correction=False)
    before = p.step()
    p.request("jump")
    route = g.transition(before.node, "jump")
    edge = route[-1]
    frames = [p.step() for _ in range(len(route) + edge.c_l + 2)]
    plan = plan_edge(edge)
    expected = blend_frames(character.codec, character.all_latents(), plan)
    blends = [f for f in frames if f.state == "blend" and f.source_motion == "walk"
              and f.target_motion == "jump"]
    assert len(blends) == edge.c_l - 1  # frame 0 of the blend is the source frame itself
    for t, f in enumerate(blends, start=1):
        assert f.node == plan.target[t]
        assert np.isclose(f.blend_weight, plan.weight[t])
        assert np.allclose(centred(character, f), expected[t], atol=1e-4)


def test_root_motion_never_jumps_at_transitions(character):
    captured = max(float(np.linalg.norm(np.diff(character.roots[m], axis=0), axis=1).max())
                   for m in character.motions)
    p = Player(character, motion="walk")
    pos, states = [], []
    for motion in ["run", "jump", "walk", "dance_a", "walk"]:
        p.request(motion)
        for _ in range(45):
            f = p.step()
            pos.append(f.position)
            states.append(f.state)
    step = np.linalg.norm(np.diff(np.array(pos), axis=0), axis=1)
    in_blend = np.array([s == "blend" for s in states[1:]])
    assert in_blend.sum() > 20
    assert step[in_blend].max() <= 1.5 * captured
    assert step.max() <= 1.5 * captured
    # the character travels (root motion is applied), in world coordinates
    assert np.linalg.norm(pos[-1] - pos[0]) > 1.0


def test_follow_path_reaches_the_end_and_jumps_on_the_way(character):
    p = Player(character, motion="walk")
    path = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]])
    p.follow(path, actions=[(0.6, "jump")], motion="walk")
    frames = []
    for _ in range(30 * 40):
        frames.append(p.step())
        if p.path_done:
            break
    assert p.path_done
    end_xy = frames[-1].position[[0, 2]] * np.array([1.0, -1.0])  # y up: ground (x, -z)
    assert np.linalg.norm(end_xy - path[-1]) < 0.6
    jumps = [i for i, f in enumerate(frames) if f.motion == "jump"]
    assert jumps, "the path action never fired"
    xy = np.array([f.position[[0, 2]] * np.array([1.0, -1.0]) for f in frames])
    # the jump starts after the character covered most of the first leg (60% of 6 = 3.6)
    assert xy[jumps[0], 0] > 2.0
    assert frames[-1].motion == "walk"  # back to the path's motion after the action
    with pytest.raises(InputError, match="does not travel|unknown motion"):
        Player(character).follow(path, motion="swim")


def test_sixty_fps_interpolates_midpoints(character):
    p30 = Player(character, motion="walk")
    p60 = Player(character, fps=60, motion="walk")
    f30 = [p30.step() for _ in range(10)]
    f60 = [p60.step() for _ in range(20)]
    z = character.all_latents()
    for k in range(9):
        assert np.allclose(f60[2 * k].vertices, f30[k].vertices, atol=1e-5)
        a, b = f30[k], f30[k + 1]
        if a.state == b.state == "play":
            mid = character.codec.decode((z[a.node] + z[b.node]) / 2)
            pos = (a.position + b.position) / 2
            assert np.allclose(f60[2 * k + 1].vertices, mid + pos.astype(np.float32), atol=1e-4)
            assert np.isclose(f60[2 * k + 1].time, (2 * k + 1) / 60)


def test_request_at_sixty_fps_shapes_the_very_next_frame(character):
    g = character.graph
    p = Player(character, fps=60, motion="walk")
    for _ in range(6):  # the 6th frame (t = 2.5 captured frames) was interpolated towards a
        p.step()        # look-ahead key, which the request must not let through
    p.request("dance_a")
    route = g.transition(p.node, "dance_a")
    f = p.step()
    if route[0].kind == "step":
        assert f.state == "play" and f.node == route[0].dst
    else:
        assert f.state == "blend" and f.target_motion == "dance_a"


def test_request_frame_reaches_that_node(character):
    target = character.frame_offsets()["jump"] + 30
    p = Player(character, motion="walk")
    p.step()
    p.request_frame(target)
    nodes = [p.step().node for _ in range(200)]
    assert target in nodes
    after = nodes[nodes.index(target):]
    assert all(character.graph.motion_of(n) == "jump" for n in after[:5])
    with pytest.raises(InputError, match="not in the graph"):
        p.request_frame(10_000)


def test_player_takes_the_output_rate_spec(sample_character):
    """The Player's bound was (0, 1000] under a comment saying more than 60 is no use, where
    `play` and `render` refused above 240: now one spec, `values.OUTPUT_FPS`, with the CLI's
    words; the capture rate itself (checked when the character was loaded) always plays."""
    from dynsurf.commands._options import check_fps

    ch = load_character(sample_character)
    assert Player(ch).fps == Player(ch, fps=ch.fps).fps == ch.fps
    assert Player(ch, fps=240).fps == 240.0
    for bad in (500, 0, float("nan")):
        with pytest.raises(InputError) as player_err:
            Player(ch, fps=bad)
        with pytest.raises(InputError) as cli_err:
            check_fps(bad)
        assert str(player_err.value).removeprefix("player fps") == \
            str(cli_err.value).removeprefix("--fps")
