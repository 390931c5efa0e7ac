"""The UI rules both interactive players read (synth/ui_rules.py): the follow camera keeps a
moving character centred, the rules' JSON is the constants, the viewer uses them."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.synth import ui_rules
from dynsurf.synth.player import MAX_FPS
from dynsurf.synth.ui_rules import CAMERA_LAG_S, FollowCamera


def test_follow_camera_centres_a_steady_mover() -> None:
    """An eased camera aimed at the character itself trailed it by speed x lag (2 m for a
    runner at 0.5 s): aimed one lag ahead along the smoothed velocity, it catches up."""
    dt, speed = 1 / 60, 4.0
    cam = FollowCamera(np.zeros(3), size=1.7)
    plain = np.zeros(3)  # the old rule: eased towards the character itself
    a = 1.0 - np.exp(-dt / CAMERA_LAG_S)
    for i in range(1, 6 * 60):  # six seconds
        here = np.array([speed * i * dt, 0.0, 0.0])
        centre = cam.update(here, dt)
        plain += a * (here - plain)
    assert here[0] - plain[0] == pytest.approx(speed * CAMERA_LAG_S, rel=0.05)
    assert abs(here[0] - centre[0]) < 0.02 * speed * CAMERA_LAG_S
    np.testing.assert_allclose(cam.velocity, [speed, 0.0, 0.0], rtol=1e-3)


def test_a_jump_is_no_velocity_and_still_settles() -> None:
    """A reset or a new path's start moves the character at once: no velocity, the view
    eases over to it and stays (no overshoot from a huge velocity)."""
    cam = FollowCamera(np.zeros(3), size=1.0)
    far = np.array([10.0, 0.0, 5.0])
    cam.update(far, 1 / 60)
    assert np.all(cam.velocity == 0.0)
    for _ in range(6 * 60):
        centre = cam.update(far, 1 / 60)
    np.testing.assert_allclose(centre, far, atol=1e-3)
    home = cam.ease_to(np.zeros(3), 10.0)  # the viewer's view going home when not following
    np.testing.assert_allclose(home, 0.0, atol=1e-6)


def test_rules_json_is_the_constants() -> None:
    ui = ui_rules.ui_rules_json()
    assert ui["camera"] == {"lag_s": ui_rules.CAMERA_LAG_S,
                            "velocity_smoothing_s": ui_rules.VELOCITY_SMOOTHING_S,
                            "jump_speed": ui_rules.CAMERA_JUMP_SPEED}
    assert ui["circle"] == {"radius": ui_rules.CIRCLE_RADIUS,
                            "lap_fraction": ui_rules.LAP_FRACTION,
                            "lap_points": ui_rules.LAP_POINTS,
                            "drawn_points": ui_rules.CIRCLE_DRAWN_POINTS,
                            "action": {"at": 0.5, "motion": "jump"}}
    assert ui["path_motion"] == "walk" and ui["readout_period_s"] == ui_rules.READOUT_PERIOD_S
    # the page's ?fps range ends at the Player's own bound (it was 240, the Player's 1000)
    assert ui["fps"] == {"min": 1, "max": MAX_FPS, "default": 60}


def test_path_motion_and_lap_actions() -> None:
    assert ui_rules.path_motion(["run", "walk"], "run") == "walk"
    assert ui_rules.path_motion(["run", "dance"], "dance") == "dance"
    assert ui_rules.lap_actions(["walk", "jump"]) == [(0.5, "jump")]
    assert ui_rules.lap_actions(["walk"]) == []


def test_the_viewer_takes_its_rules_from_here() -> None:
    """The viewer had its own CAMERA_LAG_S (0.15) and the page another (0.5)."""
    from dynsurf.view import viewer, viewer_scene

    assert not hasattr(viewer, "CAMERA_LAG_S")  # the follow is ui_rules.FollowCamera
    assert viewer.CIRCLE_RADIUS is ui_rules.CIRCLE_RADIUS
    assert viewer.READOUT_PERIOD_S is ui_rules.READOUT_PERIOD_S
    assert len(viewer_scene.circle_arc(np.zeros(2), 1.0, 0.0, 1.0)) == ui_rules.LAP_POINTS
    assert len(viewer_scene.circle_path(np.zeros(2), 1.0)) == ui_rules.CIRCLE_DRAWN_POINTS
