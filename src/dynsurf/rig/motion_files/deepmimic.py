"""DeepMimic humanoid clips (the JSON `.txt` files pybullet ships and the sample is made
from), read with the sample's own reader (`dynsurf.data.sample.clips`) onto the sample's
own skeleton (`dynsurf.data.sample.skeleton`), humanoid labels filled.

The clip is kept at its own frame rate (no resampling here; `retarget` resamples to the
character's). Its rest pose is the mocap's zero pose: limbs hanging straight, feet forward
(+X), Y up, metres; the ankles stand `SOLE_BELOW_ANKLE` above the floor."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dynsurf.data.sample.clips import load_motion, read_clip
from dynsurf.data.sample.skeleton import JOINTS, SOLE_BELOW_ANKLE, load_skeleton
from dynsurf.errors import InputError
from dynsurf.rig.motion_files.base import MotionClip, MotionFormat, read_checked
from dynsurf.rig.skeleton import Poses, Skeleton
from dynsurf.values import CAPTURE_FPS

#: largest clip file read (bytes; pybullet's longest is ~200 kB)
MAX_BYTES = 64 << 20

#: DeepMimic joint -> humanoid label (its "neck" carries the head; its shoulders are the
#: ball joints of the upper arms, it has no clavicles)
LABELS: dict[str, str] = {
    "root": "hips", "chest": "chest", "neck": "neck",
    **{f"{s}_{j}": f"{s}_{lab}" for s in ("left", "right") for j, lab in (
        ("hip", "upper_leg"), ("knee", "lower_leg"), ("ankle", "foot"),
        ("shoulder", "upper_arm"), ("elbow", "lower_arm"), ("wrist", "hand"))},
}


def humanoid_skeleton() -> Skeleton:
    """The DeepMimic humanoid as a rig `Skeleton`: joints in `JOINTS` order, rest = the zero
    pose with the root at its standing height (soles on y = 0), labels from `LABELS`."""
    sk = load_skeleton()
    offsets = np.array(sk.offsets, dtype=np.float64)
    rest = np.zeros_like(offsets)
    for j, p in enumerate(sk.parents):
        rest[j] = offsets[j] + (rest[p] if p >= 0 else 0.0)
    ankles = [JOINTS.index("left_ankle"), JOINTS.index("right_ankle")]
    offsets[0] = [0.0, -float(rest[ankles, 1].min()) + SOLE_BELOW_ANKLE, 0.0]
    return Skeleton(tuple(JOINTS), np.array(sk.parents, dtype=np.int64), offsets,
                    tuple(LABELS.get(n, "") for n in JOINTS))


def read_deepmimic(path: str | Path) -> MotionClip:
    """Read a DeepMimic humanoid clip file into a `MotionClip` at the clip's own rate (a
    cyclic clip has its end-to-start mismatch spread over the cycle, as the sample does)."""
    path = Path(path)
    # read once, as a regular file of bounded size, no link: what is parsed is what was
    # checked (a second read by name could meet another file swapped in meanwhile)
    data = read_checked(path, MAX_BYTES)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(f"not a readable humanoid motion clip (not UTF-8: {e.reason} at "
                         f"byte {e.start})", path=path) from None
    raw = read_clip(path.stem, path, text=text)
    duration = float(raw.times[-1])
    fps = (len(raw.times) - 1) / duration
    CAPTURE_FPS.check(fps, "the clip's frame rate", path=path)
    m = load_motion(path.stem, fps, path=path, raw=raw)
    skeleton = humanoid_skeleton()
    T, J = len(m), skeleton.num_joints
    q = np.zeros((T, J, 4))
    q[..., 3] = 1.0
    C = m.rotations.shape[1]
    q[:, :C] = Rotation.from_matrix(m.rotations.reshape(-1, 3, 3)).as_quat().reshape(T, C, 4)
    notes = [f"cyclic clip: {m.loop_correction_deg:.2g} degrees of end-to-start mismatch "
             "spread over the cycle"] if m.loop == "wrap" else []
    return MotionClip(name=path.stem.removeprefix("humanoid3d_"), source=path,
                      skeleton=skeleton, poses=Poses(q, m.root_pos), fps=float(m.fps),
                      units_scale=1.0, up_axis="y", foot_ground=SOLE_BELOW_ANKLE, notes=notes)


FORMATS = (MotionFormat("deepmimic", (".txt", ".json"), read_deepmimic,
                        "DeepMimic humanoid clip (.txt/.json)"),)
