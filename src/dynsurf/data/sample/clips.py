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
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from dynsurf.errors import InputError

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


def available_clips() -> list[str]:
    """Names of the humanoid clips that ship with pybullet (``walk``, ``run``, ...)."""
    files = motions_dir().glob("humanoid3d_*.txt")
    return sorted(p.stem.removeprefix("humanoid3d_") for p in files)


def clip_path(name: str) -> Path:
    return motions_dir() / f"humanoid3d_{name}.txt"


def resolve_clip_names(spec: str | list[str]) -> list[str]:
    """`--clips` value ("all" or comma-separated names) -> validated list, in the given order."""
    valid = available_clips()
    if isinstance(spec, str):
        parts = [s.strip() for s in spec.split(",") if s.strip()]
        names = valid if spec.strip() == "all" else parts
    else:
        names = list(spec)
    if not names:
        raise InputError(f"no clips given; valid clips: {', '.join(valid)} (or 'all')")
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise InputError(
            f"unknown clip(s) {', '.join(map(repr, unknown))}; valid clips: {', '.join(valid)}"
            " (or 'all')"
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
    for rotations, linear for positions)."""
    if fps <= 0:
        raise InputError(f"fps must be positive, got {fps}")
    raw = read_clip(name, path) if raw is None else raw
    duration = float(raw.times[-1])
    source_fps = (len(raw.times) - 1) / duration
    if raw.loop == "wrap":
        rots, pos, worst = _close_loop(raw)
        # an integer number of frames per cycle; the frame at the cycle's end (a duplicate of
        # frame 0) is left out
        n = max(2, int(round(duration * fps)))
        t = np.arange(n) * (duration / n)
    else:
        rots, pos, worst = raw.rotations, raw.root_pos, 0.0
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
    )
