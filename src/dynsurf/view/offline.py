"""Offline synthesis and rendering: a script ("walk 4s, run 4s, jump") or a path run becomes a
stream of Player frames, then a shaded video / PNG frames and optionally an exported mesh
sequence; `interpolation_strip` draws the paper's Fig 7 (latent interpolation, blue->red).

The camera follows the character: its target is the root trajectory smoothed over about a
second (the whole run is synthesised first, so the smoothing looks ahead and never lags),
seen from the side of the overall direction of travel."""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter1d

from dynsurf.errors import InputError
from dynsurf.synth.player import Player, PlayerFrame
from dynsurf.synth.root_motion import from_ground, to_ground, up_index
from dynsurf.synth.script import Action
from dynsurf.view.render import (
    Renderer,
    Style,
    blend_colour,
    motion_colour,
    orbit_camera,
)

#: Fig 7 colours: source blue, target red
SOURCE_BLUE = np.array([0.20, 0.40, 0.90], np.float32)
TARGET_RED = np.array([0.90, 0.20, 0.20], np.float32)


# ---------------------------------------------------------------------------- synthesis
def script_frames(player: Player, actions: Sequence[Action]) -> Iterator[PlayerFrame]:
    """Play a parsed script. Action i requests its motion (the transition counts towards its
    duration); without a duration it plays until the motion has shown a clip's length of
    frames (blend into it included), or until the clip ends and playback leaves it."""
    ch = player.character
    longest = max(ch.frames(m) for m in ch.motions)
    for i, act in enumerate(actions):
        if i > 0 or player.current_motion != act.motion:
            player.request(act.motion)
        n = act.duration_frames(player.fps)
        if n is not None:
            for _ in range(n):
                yield player.step()
            continue
        length = max(1, round(ch.frames(act.motion) * player.fps / player.source_fps))
        cap = int(math.ceil(6 * longest * player.fps / player.source_fps)) + length + 10
        shown = 0
        for _ in range(cap):
            f = player.step()
            yield f
            if f.motion == act.motion:
                shown += 1
            elif shown:
                break  # the clip ended and playback left it
            if shown >= length:
                break
        else:
            raise InputError(
                f"script action {i + 1} ({act.motion!r}): the motion was not reached and played "
                f"within {cap} frames (is it reachable in the graph?)"
            )


def path_frames(player: Player, points: np.ndarray, actions: Sequence[tuple[float, str]] = (),
                motion: str | None = None, max_seconds: float | None = None
                ) -> Iterator[PlayerFrame]:
    """Follow a ground polyline until its end (or a time cap well beyond the expected time)."""
    player.follow(points, actions, motion=motion)
    limit = max_seconds or (3.0 * (player.path_seconds() or 0.0) + 10.0)
    for _ in range(int(limit * player.fps)):
        yield player.step()
        if player.path_done:
            return
    raise InputError(f"the character did not reach the end of the path within {limit:.0f} s")


def frame_colour(character: Any, frame: PlayerFrame) -> np.ndarray:
    """Colour per motion; blend frames mix the source and target colours by weight."""
    idx = {m: i for i, m in enumerate(character.motions)}
    c_src = motion_colour(idx[frame.source_motion])
    if frame.state != "blend":
        return c_src
    return blend_colour(c_src, motion_colour(idx[frame.target_motion]), frame.blend_weight)


# ---------------------------------------------------------------------------- rendering
@dataclass
class Track:
    """What the camera needs from a synthesised run (render space, y up)."""

    targets: np.ndarray  # (T, 3) smoothed look-at points
    azimuth_deg: float
    distance: float
    ground: float
    grid: float


def _nice(x: float) -> float:
    e = 10 ** math.floor(math.log10(x))
    for m in (1, 2, 2.5, 5, 10):
        if x <= m * e:
            return m * e
    return 10 * e


def plan_track(renderer: Renderer, frames: Sequence[PlayerFrame], fps: float,
               fov_y_deg: float = 35.0) -> Track:
    pos = np.array([renderer.to_render_space(f.position[None])[0] for f in frames])
    lows, highs = [], []
    for f in frames[:: max(1, len(frames) // 64)]:
        v = renderer.to_render_space(f.vertices)
        lows.append(float(v[:, 1].min()))
        highs.append(float(np.ptp(v[:, 1])))
    ground = min(lows)
    height = float(np.median(highs))
    smooth = gaussian_filter1d(pos, sigma=max(1.0, 0.6 * fps), axis=0, mode="nearest")
    targets = smooth.copy()
    targets[:, 1] = ground + 0.5 * height
    travel = pos[-1] - pos[0]
    travel[1] = 0
    if float(np.linalg.norm(travel)) > 0.5 * height:
        d = travel / np.linalg.norm(travel)
        side = np.array([d[2], 0.0, -d[0]])
        off = side * math.cos(math.radians(35)) + d * math.sin(math.radians(35))
        az = math.degrees(math.atan2(off[0], off[2]))
    else:
        az = 30.0
    dist = height / (1.1 * math.tan(math.radians(fov_y_deg) / 2))
    return Track(targets, az, dist, ground, _nice(height / 3.5))


def render_run(character: Any, frames: Sequence[PlayerFrame], fps: float,
               size: tuple[int, int] = (640, 480), style: Style | None = None,
               progress: Callable[[int], None] | None = None) -> Iterator[np.ndarray]:
    """Shaded images of synthesised frames, the camera tracking the character."""
    r = Renderer(character.faces, character.num_vertices, size[0], size[1], character.up_axis,
                 style)
    track = plan_track(r, frames, fps)
    for i, f in enumerate(frames):
        cam = orbit_camera(track.targets[i], track.distance, track.azimuth_deg, 12.0)
        yield r.render(f.vertices, frame_colour(character, f), cam, track.ground, track.grid)
        if progress:
            progress(1)


# ---------------------------------------------------------------------------- Fig 7 strip
_FRAME_RE = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9_.\-]*)\s*(?::\s*(\d+))?\s*$")


def parse_interpolate(text: str, motions: Sequence[str]) -> tuple[tuple[str, int], ...]:
    """"walk:10:run:5", "walk:10,run:5" or "walk:run" -> ((walk, 10), (run, 5))."""
    parts = [p for p in re.split(r"[,;]", text) if p.strip()]
    if len(parts) != 2:
        toks = text.split(":")
        if len(toks) == 4:
            parts = [f"{toks[0]}:{toks[1]}", f"{toks[2]}:{toks[3]}"]
        elif len(toks) == 2:
            parts = toks
        else:
            raise InputError(
                f"--interpolate {text!r}: expected A:B with A, B = MOTION[:FRAME], e.g. "
                "'walk:10:run:5' or 'walk:10,run:5'")
    out = []
    for p in parts:
        m = _FRAME_RE.match(p)
        if not m:
            raise InputError(f"--interpolate: {p!r} is not MOTION[:FRAME]")
        name, frame = m[1], int(m[2] or 0)
        if name not in motions:
            raise InputError(f"--interpolate: unknown motion {name!r} (valid: "
                             f"{', '.join(motions)})")
        out.append((name, frame))
    return tuple(out)


def interpolation_strip(character: Any, a: tuple[str, int], b: tuple[str, int], steps: int = 7,
                        size: tuple[int, int] = (1400, 420)) -> np.ndarray:
    """Latent interpolation from frame `a` to frame `b` decoded in `steps` meshes side by side,
    coloured from blue (source) to red (target) as in the paper's Fig 7."""
    if steps < 2:
        raise InputError(f"an interpolation strip needs at least 2 steps, got {steps}")
    for name, fr in (a, b):
        if not 0 <= fr < character.frames(name):
            raise InputError(f"--interpolate: {name!r} has frames 0..{character.frames(name) - 1}, "
                             f"not {fr}")
    za, zb = character.latents[a[0]][a[1]], character.latents[b[0]][b[1]]
    ha = float(character.roots[a[0]][a[1]][up_index(character.up_axis)])
    hb = float(character.roots[b[0]][b[1]][up_index(character.up_axis)])
    w = np.linspace(0.0, 1.0, steps)
    meshes = character.codec.decode(((1 - w[:, None]) * za + w[:, None] * zb).astype(np.float32))
    g = to_ground(meshes.reshape(-1, 3), character.up_axis)
    width = float(np.ptp(g[:, 0]))
    height = float(np.ptp(meshes[0][:, up_index(character.up_axis)]))
    spacing = max(width, 0.45 * height) * 1.1
    nv = character.num_vertices
    verts, cols, faces = [], [], []
    for i in range(steps):
        place = from_ground(np.array([(i - (steps - 1) / 2) * spacing, 0.0]), character.up_axis,
                            (1 - w[i]) * ha + w[i] * hb)
        verts.append(meshes[i] + place.astype(np.float32))
        cols.append(np.repeat(blend_colour(SOURCE_BLUE, TARGET_RED, w[i])[None], nv, axis=0))
        faces.append(character.faces + i * nv)
    V, C, F = np.concatenate(verts), np.concatenate(cols), np.concatenate(faces)
    r = Renderer(F, len(V), size[0], size[1], character.up_axis)
    rv = r.to_render_space(V)
    ground = float(rv[:, 1].min())
    span = float(np.ptp(rv[:, 0])) + spacing
    fov = 12.0
    aspect = size[0] / size[1]
    dist = max(span / aspect, 1.3 * height) / (2 * math.tan(math.radians(fov) / 2)) * 1.05
    centre = np.array([float(rv[:, 0].mean()), ground + 0.5 * height, float(rv[:, 2].mean())])
    cam = orbit_camera(centre, dist, 0.0, 6.0, fov_y_deg=fov)
    return r.render(V, C, cam, ground, _nice(height / 3.5))
