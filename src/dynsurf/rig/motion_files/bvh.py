"""BVH motion capture (Biovision hierarchy): a strict reader for untrusted files.

Read with our own parser, not a PyPI one: the readers there (`bvh`, `bvhio`, `pymotion`)
either build Python objects per token without size limits, recurse per joint, or accept
malformed input silently; a motion file from the internet must give one clear error
instead. Every problem is one `InputError` naming the file and line.

What is read: HIERARCHY with ROOT / JOINT / End Site blocks, OFFSET and CHANNELS (0 to 6
channels per joint, any order, position channels on any joint), then MOTION with
`Frames: N`, `Frame Time: dt` and one line of numbers per frame. Conversions:

* rotations: the rotation channels in file order are intrinsic Euler angles in degrees
  (a joint with "Zrotation Xrotation Yrotation" has the local rotation Rz @ Rx @ Ry);
* BVH's rest pose is its OFFSET pose with zero rotations, which is exactly the Skeleton
  convention (rest = identity local rotations);
* position channels give the joint's translation from its parent (replacing OFFSET, as
  Blender's and most readers do); the root's are its world position (`Poses.root`). A
  non-root joint's translation must stay fixed in a Skeleton: its mean over the clip is
  the offset, and a translation that moves is reported in the clip's notes;
* an End Site is a leaf joint named after its parent ("<parent>_end");
* up axis Y (BVH's convention); units guessed from the skeleton's height (centimetres when
  it is taller than 10 units, otherwise metres).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dynsurf.errors import InputError
from dynsurf.rig.motion_files.base import MotionClip, MotionFormat, name_labels, read_checked
from dynsurf.rig.skeleton import MAX_JOINTS, Poses, Skeleton

#: most frames a BVH file may hold (an hour at 30 fps; above it the file is refused)
MAX_FRAMES = 108_000
#: most numbers in the MOTION block (frames x channels), so memory stays bounded (~400 MB)
MAX_VALUES = 50_000_000
#: largest file read (bytes)
MAX_BYTES = 1 << 30
#: largest joint name (characters)
MAX_NAME = 200
#: the shortest and longest frame time accepted (seconds): 10,000 fps to one frame a minute
MIN_FRAME_TIME, MAX_FRAME_TIME = 1e-4, 60.0
#: largest magnitude of an offset or a position value (file units)
MAX_COORD = 1e7
#: most lines a file may have: a line per frame (and as many blank ones), a dozen per joint
#: and some to spare; more lines (a file of newlines) would only cost memory and minutes
MAX_LINES = 2 * MAX_FRAMES + 16 * MAX_JOINTS + 1000
#: most tokens a hierarchy line holds ("CHANNELS 6" and six channel names)
_MAX_HIERARCHY_TOKENS = 8

_AXES = {"x": 0, "y": 1, "z": 2}
_CHANNEL_RE = re.compile(r"^([XYZ])(position|rotation)$", re.IGNORECASE)
_NAME_RE = re.compile(r"^[^\s{}]+$")


class _Lines:
    """The file's lines with their 1-based numbers; `error` names file and line."""

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.lines = text.split("\n")
        self.i = 0

    def error(self, message: str, line: int | None = None) -> InputError:
        n = self.i if line is None else line
        return InputError(f"line {n}: {message}", path=self.path)

    def next_tokens(self, what: str) -> list[str]:
        """The next non-blank line's tokens ("{" and "}" split off); error at the end."""
        while self.i < len(self.lines):
            line = self.lines[self.i]
            self.i += 1
            # split at most so far: a longer line is an error below, whatever its length
            toks = line.replace("{", " { ").replace("}", " } ").split(
                maxsplit=_MAX_HIERARCHY_TOKENS)
            if toks:
                return toks
        raise self.error(f"the file ends where {what} was expected (truncated?)")


def _number(lines: _Lines, tok: str, what: str) -> float:
    try:
        if "_" in tok:  # Python's float() takes "1_0" as 10; a BVH number has no "_"
            raise ValueError
        v = float(tok)
    except ValueError:
        raise lines.error(f"{what}: {tok!r} is not a number") from None
    if not math.isfinite(v):
        raise lines.error(f"{what}: {tok!r} is not finite")
    if abs(v) > MAX_COORD:
        raise lines.error(f"{what}: {tok} is out of range (|value| <= {MAX_COORD:g})")
    return v


def _read_text(path: Path) -> str:
    """The file's text (`read_checked`: a regular file of at most `MAX_BYTES`), UTF-8 (a
    byte-order mark allowed); a bad byte is an error naming its line."""
    data = read_checked(path, MAX_BYTES)
    count = data.count(b"\n") + 1
    if count > MAX_LINES:
        raise InputError(f"{count} lines, more than the {MAX_LINES} a BVH file of at most "
                         f"{MAX_FRAMES} frames and {MAX_JOINTS} joints needs", path=path)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise InputError(f"line {line}: not UTF-8 text (byte 0x{data[e.start]:02x}); a BVH "
                         "file is plain text", path=path) from None


class _Joint:
    __slots__ = ("name", "parent", "offset", "channels", "line")

    def __init__(self, name: str, parent: int, line: int) -> None:
        self.name = name
        self.parent = parent
        self.offset: np.ndarray | None = None
        self.channels: list[tuple[str, int]] = []  # ("position"|"rotation", axis)
        self.line = line


def _parse_hierarchy(lines: _Lines) -> list[_Joint]:
    """The joint tree, iteratively (no recursion: a deeply nested file cannot overflow the
    stack; `MAX_JOINTS` bounds it)."""
    toks = lines.next_tokens("HIERARCHY")
    if toks != ["HIERARCHY"]:
        raise lines.error(f"expected HIERARCHY, got {' '.join(toks)[:60]!r} (not a BVH file?)")
    joints: list[_Joint] = []
    stack: list[int] = []  # open blocks: joint index (-1 for an End Site)
    expect_open = False
    while True:
        toks = lines.next_tokens("a joint or MOTION")
        head = toks[0]
        if expect_open:
            if toks != ["{"]:
                got = " ".join(toks)[:60]
                raise lines.error(f"expected '{{' after the joint name, got {got!r}")
            expect_open = False
            continue
        if head in ("ROOT", "JOINT"):
            if head == "ROOT" and (joints or stack):
                raise lines.error("a second ROOT: a BVH file holds one skeleton")
            if head == "JOINT" and not stack:
                raise lines.error("JOINT outside the ROOT's block")
            if stack and stack[-1] < 0:
                raise lines.error("an End Site cannot have joints")
            if len(toks) != 2 or not _NAME_RE.match(toks[1]) or len(toks[1]) > MAX_NAME:
                raise lines.error(f"{head} needs one name (no spaces, at most {MAX_NAME} "
                                  "characters)")
            if len(joints) >= MAX_JOINTS:
                raise lines.error(f"more than {MAX_JOINTS} joints (End Sites included)")
            parent = stack[-1] if stack else -1
            joints.append(_Joint(toks[1], parent, lines.i))
            stack.append(len(joints) - 1)
            expect_open = True
        elif head == "End":
            if len(toks) != 2 or toks[1] != "Site":
                raise lines.error("expected 'End Site'")
            if not stack or stack[-1] < 0:
                raise lines.error("End Site outside a joint")
            if len(joints) >= MAX_JOINTS:
                raise lines.error(f"more than {MAX_JOINTS} joints (End Sites included)")
            parent = stack[-1]
            j = _Joint(f"{joints[parent].name}_end", parent, lines.i)
            j.channels = []
            joints.append(j)
            stack.append(-(len(joints)))  # negative: an End Site, -(index + 1)
            expect_open = True
        elif head == "OFFSET":
            if not stack:
                raise lines.error("OFFSET outside a joint")
            j = joints[stack[-1] if stack[-1] >= 0 else -stack[-1] - 1]
            if j.offset is not None:
                raise lines.error(f"a second OFFSET for {j.name!r}")
            if len(toks) != 4:
                raise lines.error(f"OFFSET needs 3 numbers, got {len(toks) - 1}")
            j.offset = np.array([_number(lines, t, "OFFSET") for t in toks[1:]])
        elif head == "CHANNELS":
            if not stack or stack[-1] < 0:
                raise lines.error("CHANNELS outside a joint (an End Site has none)")
            j = joints[stack[-1]]
            if j.channels:
                raise lines.error(f"a second CHANNELS for {j.name!r}")
            try:
                n = int(toks[1]) if len(toks) > 1 else -1
            except ValueError:
                n = -1
            if not 0 <= n <= 6 or len(toks) != n + 2:
                raise lines.error("CHANNELS needs a count from 0 to 6 and that many channel "
                                  f"names, got {' '.join(toks[1:])[:80]!r}")
            for name in toks[2:]:
                m = _CHANNEL_RE.match(name)
                if not m:
                    raise lines.error(f"unknown channel {name!r} (Xposition ... Zrotation)")
                ch = (m.group(2).lower(), _AXES[m.group(1).lower()])
                if ch in j.channels:
                    raise lines.error(f"channel {name} twice for {j.name!r}")
                j.channels.append(ch)
        elif head == "}":
            if len(toks) != 1:
                raise lines.error("expected '}' alone on its line")
            if not stack:
                raise lines.error("'}' without an open block")
            top = stack.pop()
            j = joints[top if top >= 0 else -top - 1]
            if j.offset is None:
                raise lines.error(f"{j.name!r} has no OFFSET")
        elif head == "MOTION":
            if stack:
                top = stack[-1] if stack[-1] >= 0 else -stack[-1] - 1
                raise lines.error(f"MOTION before the block of {joints[top].name!r} is closed "
                                  "(missing '}')")
            if not joints:
                raise lines.error("no ROOT before MOTION")
            if len(toks) != 1:
                raise lines.error("expected MOTION alone on its line")
            return joints
        else:
            raise lines.error(f"unexpected {head[:40]!r} (expected ROOT, JOINT, End Site, "
                              "OFFSET, CHANNELS, '}' or MOTION)")


def _header_value(lines: _Lines, pattern: str, what: str) -> str:
    toks = lines.next_tokens(what)
    m = re.fullmatch(pattern, " ".join(toks))
    if not m:
        raise lines.error(f"expected '{what}', got {' '.join(toks)[:60]!r}")
    return m.group(1)


def _parse_motion(lines: _Lines, channels: int) -> tuple[np.ndarray, float]:
    """The frames `(T, C)` float64 and the frame time."""
    text = _header_value(lines, r"Frames\s*:\s*(\S+)", "Frames: N")
    if not re.fullmatch(r"[-+]?[0-9]+", text):  # int() takes "1_0" and other digits too
        raise lines.error(f"Frames: {text!r} is not a whole number")
    n = int(text)
    if not 1 <= n <= MAX_FRAMES:
        raise lines.error(f"Frames: {n} is out of range (1 to {MAX_FRAMES})")
    if n * channels > MAX_VALUES:
        raise lines.error(f"{n} frames of {channels} channels is more than {MAX_VALUES} "
                          "numbers")
    text = _header_value(lines, r"Frame\s+Time\s*:\s*(\S+)", "Frame Time: SECONDS")
    try:
        if "_" in text:
            raise ValueError
        dt = float(text)
    except ValueError:
        raise lines.error(f"Frame Time: {text!r} is not a number") from None
    if not (math.isfinite(dt) and MIN_FRAME_TIME <= dt <= MAX_FRAME_TIME):
        raise lines.error(f"Frame Time: {text} is out of range ({MIN_FRAME_TIME:g} to "
                          f"{MAX_FRAME_TIME:g} seconds)")
    data = np.empty((n, channels))
    t = 0
    while t < n:
        if lines.i >= len(lines.lines):
            raise lines.error(f"the file ends after {t} of the {n} frames it declares "
                              "(truncated?)")
        line = lines.lines[lines.i]
        lines.i += 1
        if not line.strip():
            continue
        if "_" in line:  # float() takes "1_0" as 10
            bad = next(x for x in line.split() if "_" in x)
            raise lines.error(f"frame {t}: {bad[:40]!r} is not a number")
        toks = line.split(maxsplit=channels)  # one more than allowed is already an error
        if len(toks) != channels:
            got = f"more than {channels}" if len(toks) > channels else str(len(toks))
            raise lines.error(f"frame {t}: {got} numbers, the hierarchy declares {channels} "
                              "channels")
        try:
            row = np.array([float(x) for x in toks])
        except ValueError:
            bad = next(x for x in toks if not _is_float(x))
            raise lines.error(f"frame {t}: {bad[:40]!r} is not a number") from None
        if not np.isfinite(row).all():
            raise lines.error(f"frame {t}: NaN or infinite value")
        if (np.abs(row) > MAX_COORD).any():
            raise lines.error(f"frame {t}: a value is out of range (|value| <= {MAX_COORD:g})")
        data[t] = row
        t += 1
    for k in range(lines.i, len(lines.lines)):
        if lines.lines[k].strip():
            raise lines.error(f"more data after the {n} frames the file declares", line=k + 1)
    return data, dt


def _is_float(x: str) -> bool:
    try:
        float(x)
    except ValueError:
        return False
    return True


def read_bvh(path: str | Path) -> MotionClip:
    """Read a BVH file into a `MotionClip` (module docstring: conventions, limits); every
    problem is one InputError naming the file and line."""
    path = Path(path)
    lines = _Lines(path, _read_text(path))
    joints = _parse_hierarchy(lines)
    names = [j.name for j in joints]
    seen: set[str] = set()
    for j in joints:
        if j.name in seen:
            raise lines.error(f"two joints are called {j.name!r}", line=j.line)
        seen.add(j.name)
    width = sum(len(j.channels) for j in joints)
    data, dt = _parse_motion(lines, width)
    T, J = data.shape[0], len(joints)
    rot = np.zeros((T, J, 4))
    rot[..., 3] = 1.0
    offsets = np.array([j.offset for j in joints], dtype=np.float64)
    translations = np.repeat(offsets[None], T, axis=0)  # (T, J, 3)
    col = 0
    for k, j in enumerate(joints):
        order = "".join("XYZ"[a] for kind, a in j.channels if kind == "rotation")
        rcols = [col + i for i, (kind, _) in enumerate(j.channels) if kind == "rotation"]
        for i, (kind, a) in enumerate(j.channels):
            if kind == "position":
                translations[:, k, a] = data[:, col + i]
        if order:
            rot[:, k] = Rotation.from_euler(order, data[:, rcols], degrees=True).as_quat()
        col += len(j.channels)
    notes: list[str] = []
    skel_offsets = offsets.copy()
    size = max(float(np.ptp(_rest_positions(offsets, [j.parent for j in joints]), axis=0).max()),
               1e-9)
    for k, j in enumerate(joints[1:], start=1):
        if any(kind == "position" for kind, _ in j.channels):
            skel_offsets[k] = translations[:, k].mean(axis=0)
            spread = float(np.abs(translations[:, k] - skel_offsets[k]).max())
            if spread > 0.01 * size:
                notes.append(f"joint {j.name!r} translates by up to {spread:.3g} units; a "
                             "skeleton's bones keep one length, so its mean is used")
    parents = np.array([j.parent for j in joints], dtype=np.int64)
    labels = name_labels(tuple(names))
    skeleton = Skeleton(tuple(names), parents, skel_offsets, labels)
    height = float(np.ptp(skeleton.rest_positions()[:, 1]))
    scale = 0.01 if height > 10.0 else 1.0
    notes.append(f"units guessed as {'centimetres' if scale == 0.01 else 'metres'} from the "
                 f"skeleton's height ({height:.3g} units)")
    poses = Poses(rot, translations[:, 0])
    return MotionClip(name=path.stem, source=path, skeleton=skeleton, poses=poses,
                      fps=1.0 / dt, units_scale=scale, up_axis="y", foot_ground=None, notes=notes)


def _rest_positions(offsets: np.ndarray, parents: list[int]) -> np.ndarray:
    """Rest world positions `(J, 3)` of BVH offsets `(J, 3)` down the tree."""
    p = np.zeros_like(offsets)
    for k, parent in enumerate(parents):
        p[k] = offsets[k] + (p[parent] if parent >= 0 else 0.0)
    return p


FORMATS = (MotionFormat("bvh", (".bvh",), read_bvh, "BVH (.bvh)"),)
