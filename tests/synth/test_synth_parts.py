"""Script parsing, root-motion maths, blend plans and path geometry (no model needed)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from dynsurf.errors import InputError
from dynsurf.synth.blend import blend_latents, blend_weights, plan_edge
from dynsurf.synth.path_follow import PathFollower, Polyline, parse_path
from dynsurf.synth.root_motion import (
    RootState,
    fit_yaw,
    from_ground,
    root_velocities,
    to_ground,
    travel_heading,
    yaw_matrix,
)
from dynsurf.synth.script import Action, parse_script
from tests.synthetic import Loader, real_and_synthetic

MOTIONS = ["walk", "run", "jump", "dance_a"]


def test_script_parses_durations_and_cycles():
    acts = parse_script("walk 4s, run 4, jump, walk 500ms, run 30f", MOTIONS)
    assert acts == [Action("walk", 4.0), Action("run", 4.0), Action("jump"),
                    Action("walk", 0.5), Action("run", frames=30)]
    assert [a.duration_frames(60) for a in acts] == [240, 240, None, 30, 30]


def test_script_refuses_unknown_motion_listing_valid_ones():
    with pytest.raises(InputError, match="unknown motion 'swim'.*walk, run, jump, dance_a"):
        parse_script("walk 2s, swim 3s", MOTIONS)
    with pytest.raises(InputError, match="action 2"):
        parse_script("walk 2s, run fast", MOTIONS)
    with pytest.raises(InputError, match="positive"):
        parse_script("walk 0s", MOTIONS)
    with pytest.raises(InputError, match="empty"):
        parse_script("  ", MOTIONS)


@pytest.mark.parametrize("up", ["x", "y", "z"])
def test_yaw_rotation_keeps_up_and_turns_h1_to_h2(up):
    R = yaw_matrix(math.pi / 2, up)
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    up_v = from_ground(np.zeros(2), up, 1.0)
    assert np.allclose(R @ up_v, up_v)
    h1 = from_ground(np.array([1.0, 0.0]), up)
    assert np.allclose(to_ground(R @ h1, up), [0.0, 1.0])


@pytest.mark.parametrize("load", real_and_synthetic())
def test_fit_yaw_recovers_rotation_of_a_real_frame(load: Loader):
    v, _ = load("samba", slice(0, 1))
    frame = v[0] - v[0].mean(axis=0)
    rotated = frame @ yaw_matrix(0.3, "y").T
    assert math.isclose(fit_yaw(rotated, frame, "y"), 0.3, abs_tol=1e-6)
    assert math.isclose(fit_yaw(frame, rotated, "y"), -0.3, abs_tol=1e-6)


def test_root_state_integrates_turned_velocity_and_takes_height():
    st = RootState("y")
    st.turn(math.pi / 2)  # capture +x now points along world h2 = -z
    st.advance(np.array([1.0, 5.0, 0.0]), height=0.9)
    assert np.allclose(st.position, [0.0, 0.9, -1.0], atol=1e-12)
    placed = st.place(np.array([[1.0, 0.0, 0.0]]))
    assert np.allclose(placed, [[0.0, 0.9, -2.0]], atol=1e-6)


def test_root_velocities_and_heading():
    r = np.array([[0, 1, 0], [1, 1, 0], [2, 1.1, 0], [3, 1, 0]], float)
    v = root_velocities(r)
    assert np.allclose(v[0], [1, 0, 0]) and np.allclose(v[2], [1, 0.1, 0])
    assert math.isclose(travel_heading(r, "y"), 0.0, abs_tol=1e-12)
    assert travel_heading(r[:1].repeat(3, 0), "y", min_distance=1e-6) is None


def test_blend_plan_follows_the_warp_and_ends_on_both_frames():
    weights = blend_weights(8)
    assert weights[0] == 0.0 and weights[-1] == 1.0 and np.all(np.diff(weights) > 0)
    edge = SimpleNamespace(src=10, dst=50, b_v=6, warp_u=np.array([0, 1, 1, 2, 3, 4, 5, 5]),
                           warp_v=np.array([0, 0, 1, 2, 3, 3, 4, 5]))
    plan = plan_edge(edge)
    assert plan.source[0] == 10 and plan.target[-1] == 50 and plan.target[0] == 45
    z = np.random.default_rng(0).normal(size=(60, 4)).astype(np.float32)
    zb = blend_latents(z, plan)
    assert np.allclose(zb[0], z[10]) and np.allclose(zb[-1], z[50])
    t = 3
    a = plan.weight[t]
    assert np.allclose(zb[t], (1 - a) * z[10 + 2] + a * z[45 + 2], atol=1e-6)


def test_polyline_projection_and_follower_fires_actions():
    path = Polyline(parse_path("0,0; 4,0; 4,3"))
    assert math.isclose(path.length, 7.0)
    assert np.allclose(path.point_at(5.0), [4.0, 1.0])
    assert math.isclose(path.project(np.array([2.0, 0.5])), 2.0)
    from dynsurf.synth.path_follow import PathAction

    f = PathFollower(path, lookahead=0.5, end_tolerance=0.2,
                     actions=[PathAction(0.6, "jump")])
    fired_at = None
    for s in np.linspace(0, 7, 71):
        heading, fired = f.update(path.point_at(s))
        if fired:
            fired_at = s
    assert fired_at is not None and 4.1 <= fired_at <= 4.4  # 60% of 7 = 4.2
    assert f.done
    with pytest.raises(InputError, match="at least 2"):
        parse_path("1,2")
    with pytest.raises(InputError, match="'x,y'"):
        parse_path("1,2; 3")


def test_a_path_ending_near_its_start_is_not_done_at_the_start():
    path = Polyline(parse_path("0,0; 5,0; 5,5; 0,5; 0,1"))
    f = PathFollower(path, lookahead=2.0, end_tolerance=1.3)
    f.update(np.array([0.0, 0.0]))
    assert not f.done
    for s in np.linspace(0, path.length, 200):
        f.update(path.point_at(s))
    assert f.done
