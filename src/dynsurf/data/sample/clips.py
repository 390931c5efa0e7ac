"""The motion-capture clips shipped in the `pybullet` package (DeepMimic humanoid format).

A clip file is JSON ``{"Loop": "wrap"|"none", "Frames": [[dt, root_pos(3), root_quat(4),
chest(4), neck(4), r_hip(4), r_knee(1), r_ankle(4), r_shoulder(4), r_elbow(1), l_hip(4),
l_knee(1), l_ankle(4), l_shoulder(4), l_elbow(1)], ...]}``: quaternions w,x,y,z (not always
unit length), rotations local to the parent joint, the root's in world axes (Y up, facing +X),
knees and elbows hinges about local +z. `dt` is the time to the next frame.

Here a clip becomes a `Motion`: local rotation matrices of every joint of the skeleton in
`skeleton.JOINTS` order, resampled to the dataset frame rate; a cyclic ("wrap") clip has its
small end-to-start mismatch spread over the cycle and its duplicated end frame dropped, so
that playing it in a loop is seamless.

A standing clip (`STANDING`: ``stand``) holds the pose of a captured stance (the jump's first
frame, both feet planted) still for `STAND_SECONDS`: what `stop()` ends in.

Turning clips (`TURNING`: ``walk_left``, ``walk_right``, ``run_left``, ``run_right``) are derived
from the straight ``walk`` and ``run`` at the skeleton level, before a body is posed: a constant
yaw rate on the root orientation, the root path integrated along the turning heading, and the
lean into the turn that a steady turn needs (roll about the direction of travel by
atan(v * omega / g)). They hold one gait cycle plus its closing frame (the first frame again,
turned by one cycle's yaw and moved by one stride), so the cycle can be found without a loop
in capture coordinates (graph/family_detect.py `turning_cycle`). They are opt-in (named in
`clips`), not part of "all": see docs/steering.md for how natural they are.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from dynsurf.errors import InputError
from dynsurf.values import CAPTURE_FPS

FRAME_WIDTH = 44
#: largest magnitude of any number in a clip (seconds, metres, quaternion parts, radians):
#: beyond it the surface a clip drives leaves float32's range
MAX_VALUE = 1e7
# (joint name, first column, kind) of every rotation stored in a frame, in file order
CHANNELS: list[tuple[str, int, str]] = [
    ("root", 4, "quat"),
    ("chest", 8, "quat"),
    ("neck", 12, "quat"),
    ("right_hip", 16, "quat"),
    ("right_knee", 20, "hinge"),
    ("right_ankle", 21, "quat"),
    ("right_shoulder", 25, "quat"),
    ("right_elbow", 29, "hinge"),
    ("left_hip", 30, "quat"),
    ("left_knee", 34, "hinge"),
    ("left_ankle", 35, "quat"),
    ("left_shoulder", 39, "quat"),
    ("left_elbow", 43, "hinge"),
]
CHANNEL_NAMES = [c[0] for c in CHANNELS]


def motions_dir() -> Path:
    """Folder of the humanoid clips inside the installed pybullet_data package."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "data" / "motions"


#: derived turning clips: name -> (straight clip, turn direction: +1 left, -1 right)
TURNING: dict[str, tuple[str, int]] = {
    "walk_left": ("walk", 1), "walk_right": ("walk", -1),
    "run_left": ("run", 1), "run_right": ("run", -1),
}
#: derived standing clips: name -> (clip, frame whose pose is held)
STANDING: dict[str, tuple[str, int]] = {"stand": ("jump", 0)}
#: length of a standing clip, seconds
STAND_SECONDS = 1.0
#: yaw rate of the turning clips, degrees per second (a walking turn of radius ~1.4 m)
TURN_DEG_S = 45.0
#: gravity (m/s^2) for the lean into a turn
GRAVITY = 9.81


def available_clips() -> list[str]:
    """Names of the humanoid clips that ship with pybullet (``walk``, ``run``, ...)."""
    files = motions_dir().glob("humanoid3d_*.txt")
    return sorted(p.stem.removeprefix("humanoid3d_") for p in files)


def clip_path(name: str) -> Path:
    return motions_dir() / f"humanoid3d_{name}.txt"


def resolve_clip_names(spec: str | list[str]) -> list[str]:
    """`--clips` value ("all" or comma-separated names) -> validated list, in the given order."""
    shipped = available_clips()
    valid = shipped + [n for n, (base, _) in [*TURNING.items(), *STANDING.items()]
                       if base in shipped]
    if isinstance(spec, str):
        parts = [s.strip() for s in spec.split(",") if s.strip()]
        names = shipped if spec.strip() == "all" else parts
    else:
        names = list(spec)
    if not names:
        raise InputError(f"no clips given; valid clips: {', '.join(valid)} (or 'all')")
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise InputError(
            f"unknown clip(s) {', '.join(map(repr, unknown))}; valid clips: {', '.join(valid)}"
            " (or 'all': the shipped ones)"
        )
    if len(set(names)) != len(names):
        raise InputError(f"clip listed twice in {', '.join(names)}")
    return names


@dataclass
class Motion:
    """A clip as sampled rotations: frame k is at time k / fps."""

    name: str
    source: str  # path of the clip file
    loop: str  # "wrap" or "none"
    fps: float
    root_pos: np.ndarray  # (T, 3) metres in the mocap's own (skeleton) scale
    rotations: np.ndarray  # (T, len(CHANNELS), 3, 3) local rotations, root's in world axes
    source_fps: float
    loop_correction_deg: float = 0.0  # largest rotation spread over the cycle to close it
    cycle_travel: np.ndarray | None = None  # (3,) root displacement over one cycle (wrap clips)
    turn_deg_s: float = 0.0  # yaw rate a derived turning clip was given (deg/s, left +)
    lean_deg: float = 0.0  # its lean into the turn (degrees)

    def __len__(self) -> int:
        return int(self.root_pos.shape[0])


@dataclass
class RawClip:
    name: str
    source: Path
    loop: str
    times: np.ndarray  # (F,) seconds
    root_pos: np.ndarray  # (F, 3)
    rotations: list[Rotation]  # one Rotation of length F per channel
    hinge: dict[str, np.ndarray]  # hinge channel -> (F,) angles


def read_clip(name: str, path: Path | None = None, *, text: str | None = None) -> RawClip:
    """Parse one clip file (or `text`, its content already read: an untrusted file is read
    once, by its checked reader); malformed content is an InputError naming the file and
    frame."""
    path = path or clip_path(name)
    try:
        data = json.loads(path.read_text() if text is None else text)
        if not isinstance(data, dict):
            raise TypeError("expected a JSON object with Loop and Frames")
        loop = data["Loop"]
        frames = data["Frames"]
    except RecursionError:  # `[[[[...` nested deeper than the parser recurses
        raise InputError("not a readable humanoid motion clip (nested too deeply)",
                         path=path) from None
    # ValueError: a number of more digits than Python converts (and JSONDecodeError)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(f"not a readable humanoid motion clip ({e})", path=path) from e
    if loop not in ("wrap", "none"):
        raise InputError(f"Loop must be 'wrap' or 'none', got {loop!r}", path=path)
    if not isinstance(frames, list):
        raise InputError("Frames must be a list of frames", path=path)
    for i, f in enumerate(frames):
        # numbers only: not a string (numpy would parse "1.5"), not true/false (ints to it)
        if (not isinstance(f, list) or len(f) != FRAME_WIDTH
                or not all(type(x) in (int, float) for x in f)):
            raise InputError(f"expected {FRAME_WIDTH} numbers per frame", path=path, frame=i)
        if any(type(x) is int and abs(x) > MAX_VALUE for x in f):  # maybe beyond float64
            raise InputError(f"a value is out of range (|value| <= {MAX_VALUE:g})", path=path,
                             frame=i)
    a = np.asarray(frames, dtype=np.float64).reshape(len(frames), FRAME_WIDTH)
    if a.shape[0] < 2:
        raise InputError("a clip needs at least 2 frames", path=path)
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        raise InputError("non-finite value", path=path, frame=int(np.nonzero(bad)[0][0]))
    big = (np.abs(a) > MAX_VALUE).any(axis=1)
    if big.any():
        raise InputError(f"a value is out of range (|value| <= {MAX_VALUE:g})", path=path,
                         frame=int(np.nonzero(big)[0][0]))
    dt = a[:-1, 0]
    if (dt <= 0).any():
        raise InputError("frame duration must be positive", path=path,
                         frame=int(np.nonzero(dt <= 0)[0][0]))
    times = np.concatenate([[0.0], np.cumsum(dt)])
    rots, hinge = [], {}
    for cname, col, kind in CHANNELS:
        if kind == "quat":
            q = a[:, col:col + 4]
            n = np.linalg.norm(q, axis=1)
            if (n < 1e-6).any():
                raise InputError(f"zero quaternion for {cname}", path=path,
                                 frame=int(np.nonzero(n < 1e-6)[0][0]))
            rots.append(Rotation.from_quat(q[:, [1, 2, 3, 0]] / n[:, None]))  # w,x,y,z -> x,y,z,w
        else:
            hinge[cname] = a[:, col].copy()
            rots.append(_hinge_rotations(a[:, col]))
    return RawClip(name, path, loop, times, a[:, 1:4].copy(), rots, hinge)


def _heading(r: Rotation) -> float:
    """Angle about +Y (up) of the direction the rotated +X (forward) points to."""
    f = r.apply([1.0, 0.0, 0.0])
    return float(np.arctan2(-f[2], f[0]))


def _hinge_rotations(angles: np.ndarray) -> Rotation:
    return Rotation.from_rotvec(np.outer(angles, [0.0, 0.0, 1.0]))


def _close_loop(raw: RawClip) -> tuple[list[Rotation], np.ndarray, float]:
    """Spread the end-to-start mismatch of a cyclic clip over its cycle (linearly in time),
    so that its last frame equals its first (up to the root's travel). The root's heading
    drift is removed too, and its travel direction turned with it."""
    s = raw.times / raw.times[-1]
    rots, worst = [], 0.0
    for cname, r in zip(CHANNEL_NAMES, raw.rotations, strict=True):
        if cname in raw.hinge:
            h = raw.hinge[cname]
            worst = max(worst, float(np.degrees(abs(h[0] - h[-1]))))
            rots.append(_hinge_rotations(h + (h[0] - h[-1]) * s))
            continue
        residual = r[0] * r[-1].inv()  # world-side correction that maps the end onto the start
        worst = max(worst, float(np.degrees(residual.magnitude())))
        rots.append(Rotation.from_rotvec(np.outer(s, residual.as_rotvec())) * r)
    # root travel: turn each step by the root's heading correction; close the height
    dpsi = _heading(raw.rotations[0][0]) - _heading(raw.rotations[0][-1])
    dpsi = (dpsi + np.pi) % (2 * np.pi) - np.pi
    turn = Rotation.from_rotvec(np.outer(s[:-1] * dpsi, [0.0, 1.0, 0.0]))
    steps = turn.apply(np.diff(raw.root_pos, axis=0))
    pos = np.concatenate([raw.root_pos[:1], raw.root_pos[:1] + np.cumsum(steps, axis=0)])
    pos[:, 1] += (raw.root_pos[0, 1] - pos[-1, 1]) * s
    return rots, pos, worst


def load_motion(name: str, fps: float, *, path: Path | None = None,
                raw: RawClip | None = None) -> Motion:
    """Read a clip (or take `raw`, one `read_clip` parsed) and resample it to `fps` (slerp
    for rotations, linear for positions); a `TURNING` or `STANDING` name is derived from its
    straight clip (`turning_motion`, `standing_motion`)."""
    fps = CAPTURE_FPS.check(fps, "fps")
    if path is None and raw is None and name in TURNING:
        base, side = TURNING[name]
        return turning_motion(load_motion(base, fps), name, side * TURN_DEG_S)
    if path is None and raw is None and name in STANDING:
        base, frame = STANDING[name]
        return standing_motion(load_motion(base, fps), name, frame, STAND_SECONDS)
    raw = read_clip(name, path) if raw is None else raw
    duration = float(raw.times[-1])
    source_fps = (len(raw.times) - 1) / duration
    if raw.loop == "wrap":
        rots, pos, worst = _close_loop(raw)
        travel = pos[-1] - pos[0]
        # an integer number of frames per cycle; the frame at the cycle's end (a duplicate of
        # frame 0) is left out
        n = max(2, int(round(duration * fps)))
        t = np.arange(n) * (duration / n)
    else:
        rots, pos, worst = raw.rotations, raw.root_pos, 0.0
        travel = None
        n = int(np.floor(duration * fps + 1e-3)) + 1  # dt is rounded in the files
        t = np.arange(n) / fps
    t = np.clip(t, 0.0, duration)
    out = np.empty((n, len(CHANNELS), 3, 3))
    for j, r in enumerate(rots):
        out[:, j] = Slerp(raw.times, r)(t).as_matrix()
    root = np.stack([np.interp(t, raw.times, pos[:, k]) for k in range(3)], axis=1)
    return Motion(
        name=name,
        source=str(raw.source),
        loop=raw.loop,
        fps=float(fps),
        root_pos=root,
        rotations=out,
        source_fps=source_fps,
        loop_correction_deg=worst,
        cycle_travel=travel,
    )


def turning_motion(straight: Motion, name: str, turn_deg_s: float) -> Motion:
    """A steady turn made from a cyclic straight `Motion` (module docstring): frame k's root
    orientation is yawed by psi_k = omega k / fps about the up axis (+Y) and rolled into the
    turn by atan(v omega / g) about the straight clip's direction of travel (v its mean
    speed); its root path integrates the straight steps turned by the heading at each step's
    middle. T + 1 frames (T the straight cycle): the last repeats frame 0 one cycle on."""
    if straight.loop != "wrap" or straight.cycle_travel is None:
        raise InputError(f"turning clip {name!r}: {straight.name!r} is not cyclic")
    T, fps = len(straight), straight.fps
    idx = np.arange(T + 1) % T
    root = straight.root_pos[idx].copy()
    root[T] = straight.root_pos[0] + straight.cycle_travel  # (T + 1, 3) straight, one cycle on
    omega = np.radians(turn_deg_s)  # rad/s, counter-clockwise seen from above (+Y)
    travel = np.asarray(straight.cycle_travel, np.float64)
    v = float(np.hypot(travel[0], travel[2])) * fps / T  # mean ground speed, m/s
    lean = -math.atan(v * omega / GRAVITY)  # about +X: negative tilts +Y towards -Z (left)
    forward = np.array([travel[0], 0.0, travel[2]]) / max(float(np.hypot(travel[0], travel[2])),
                                                          1e-12)
    psi = omega * np.arange(T + 1) / fps
    tilt = Rotation.from_rotvec(lean * forward)
    yaw = Rotation.from_rotvec(np.outer(psi, [0.0, 1.0, 0.0]))
    rot = straight.rotations[idx].copy()
    rot[:, 0] = (yaw * tilt * Rotation.from_matrix(rot[:, 0])).as_matrix()
    steps = np.diff(root, axis=0)  # (T, 3)
    mid = Rotation.from_rotvec(np.outer(psi[:-1] + omega / (2 * fps), [0.0, 1.0, 0.0]))
    path = np.concatenate([root[:1], root[:1] + np.cumsum(mid.apply(steps), axis=0)])
    return Motion(name=name, source=straight.source, loop="none", fps=fps, root_pos=path,
                  rotations=rot, source_fps=straight.source_fps,
                  loop_correction_deg=straight.loop_correction_deg,
                  turn_deg_s=float(turn_deg_s), lean_deg=float(np.degrees(lean)))


def standing_motion(source: Motion, name: str, frame: int, seconds: float) -> Motion:
    """A clip that stands still in `source`'s pose at `frame` (a stance with both feet
    planted: the jump's first frame), held for `seconds`, cyclic: the motion `stop()` ends in
    (docs/steering.md "Stop"). The pose is captured; holding it still is the derivation."""
    n = max(2, int(round(seconds * source.fps)))
    return Motion(name=name, source=source.source, loop="wrap", fps=source.fps,
                  root_pos=np.repeat(source.root_pos[frame : frame + 1], n, axis=0),
                  rotations=np.repeat(source.rotations[frame : frame + 1], n, axis=0),
                  source_fps=source.source_fps, cycle_travel=np.zeros(3))
