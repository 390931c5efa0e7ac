"""The interactive players' UI rules, in one place: `dynsurf play`'s viewer (`view/viewer.py`)
and the static web page (`deploy/web_assets.py` writes them into the character's assets as the
`ui` object; the page's `web/js/app.js` reads them from there) follow the character, walk in
circles, pick the path motion and bound the output rate by these, so the two cannot drift.

It sits in `synth/` (beside the Player) because `view` and `deploy` are sibling layers: the
home both read must lie below both.

The follow camera (`FollowCamera`, ported in `web/js/follow_camera.js`) eases the view's centre
towards where the character will be one time constant ahead: its smoothed ground velocity
times the lag. Aimed at the character itself, an eased camera trails a moving one by speed x
lag (a runner at 0.5 s: 2 m, under the web page's panel), so the lag only sets how smooth the
view is, not how far behind it stays."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dynsurf.values import OUTPUT_FPS

#: the follow camera's time constant (s): 0.5 averages a gait's sway (about 1 Hz, kept to a
#: third) where 0.15 shook with it; aiming ahead keeps a moving character centred anyway
CAMERA_LAG_S = 0.5
#: time constant (s) of the followed character's ground-velocity estimate (the sway averaged)
VELOCITY_SMOOTHING_S = 0.3
#: a frame-to-frame move faster than this (character sizes per second) is a jump (a reset, a
#: new path's start), not a velocity: the estimate takes zero for it
CAMERA_JUMP_SPEED = 4.0
#: radius of the "walk in circles" path, in character sizes (heights)
CIRCLE_RADIUS = 2.0
#: the part of the circle one lap walks: a path that ends where it starts is done at once
LAP_FRACTION = 0.9
#: points of one lap's arc (the polyline the Player follows)
LAP_POINTS = 30
#: points of the circle drawn on the ground (closed: the first repeated last)
CIRCLE_DRAWN_POINTS = 65
#: what each lap does on the way, as (fraction of the lap, motion), if the character has it
LAP_ACTION = (0.5, "jump")
#: paths are walked in this motion when the character has it, else in the current motion
PATH_MOTION = "walk"
#: seconds between refreshes of the readouts (the fps text; also when a finished lap restarts)
READOUT_PERIOD_S = 0.25
#: the web page's output rates (`?fps=F`, whole numbers): the CLI's `--fps` range, one spec
OUTPUT_FPS_MIN = int(OUTPUT_FPS.lo)
OUTPUT_FPS_MAX = int(OUTPUT_FPS.hi)
#: the web page's output rate when `?fps` is not given (latent upsampling of 30 fps captures)
OUTPUT_FPS_DEFAULT = 60


def path_motion(motions: Sequence[str], current: str) -> str:
    """The motion a path is walked in: PATH_MOTION if the character has it, else `current`."""
    return PATH_MOTION if PATH_MOTION in motions else current


def lap_actions(motions: Sequence[str]) -> list[tuple[float, str]]:
    """The (fraction, motion) actions of one lap: LAP_ACTION if the character has its motion."""
    return [LAP_ACTION] if LAP_ACTION[1] in motions else []


def ui_rules_json() -> dict[str, object]:
    """The rules as the web assets' `ui` object (docs/web.md "UI rules"); the page refuses a
    character without it."""
    return {
        "camera": {"lag_s": CAMERA_LAG_S, "velocity_smoothing_s": VELOCITY_SMOOTHING_S,
                   "jump_speed": CAMERA_JUMP_SPEED},
        "circle": {"radius": CIRCLE_RADIUS, "lap_fraction": LAP_FRACTION,
                   "lap_points": LAP_POINTS, "drawn_points": CIRCLE_DRAWN_POINTS,
                   "action": {"at": LAP_ACTION[0], "motion": LAP_ACTION[1]}},
        "path_motion": PATH_MOTION,
        "readout_period_s": READOUT_PERIOD_S,
        "fps": {"min": OUTPUT_FPS_MIN, "max": OUTPUT_FPS_MAX, "default": OUTPUT_FPS_DEFAULT},
    }


class FollowCamera:
    """The follow rule: each frame, `update(position (3,), dt)` moves the view's centre `(3,)`
    a step of time constant CAMERA_LAG_S towards `position` plus its smoothed velocity times
    CAMERA_LAG_S, so a character moving at a steady speed stays centred. `size` is the
    character's size (for CAMERA_JUMP_SPEED); `centre` starts at `start` (3,)."""

    def __init__(self, start: np.ndarray, size: float):
        self.centre = np.array(start, dtype=np.float64)
        self.velocity = np.zeros(3)
        self.size = float(size)
        self._last = self.centre.copy()

    def track(self, position: np.ndarray, dt: float) -> None:
        """Update the velocity estimate from the character's `position` (3,) `dt` s later."""
        p = np.asarray(position, dtype=np.float64)
        if dt > 0:
            step = (p - self._last) / dt
            if float(np.linalg.norm(step)) > CAMERA_JUMP_SPEED * self.size:
                step = np.zeros(3)
            self.velocity += (1.0 - math.exp(-dt / VELOCITY_SMOOTHING_S)) * (step - self.velocity)
        self._last = p.copy()

    def update(self, position: np.ndarray, dt: float) -> np.ndarray:
        """`track` the character, then ease the centre towards where it will be: the new
        centre `(3,)`."""
        self.track(position, dt)
        return self.ease_to(self._last + self.velocity * CAMERA_LAG_S, dt)

    def ease_to(self, point: np.ndarray, dt: float) -> np.ndarray:
        """One eased step (time constant CAMERA_LAG_S) of the centre towards `point` (3,) (the
        viewer's view returning home when it stops following): the new centre `(3,)`."""
        if dt > 0:
            a = 1.0 - math.exp(-dt / CAMERA_LAG_S)
            self.centre += a * (np.asarray(point, dtype=np.float64) - self.centre)
        return self.centre.copy()
