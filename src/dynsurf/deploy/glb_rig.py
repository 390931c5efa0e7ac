"""`dynsurf export CHARACTER -o x.glb --rig`: a character's kinematic rig as a glTF 2.0 skin,
so engines and DCC tools (Blender, three.js `SkeletonUtils.retargetClip`, Unity Humanoid,
Unreal's IK Retargeter) see a real skeleton they can retarget other animation onto.

Scene (docs/formats.md, "Rigged glTF"):

    <name> rig      the armature: a plain node, no transform, parent of the root joint
      Hips ...      one node per joint, the real hierarchy: translation = rest offset,
                    rotation animated; the root joint's translation animated (root motion)
    <name>          the skinned mesh, at the scene root without a transform (glTF's rule),
                    with the corrective's blend shapes as morph targets

Everything is written in glTF's space (+Y up, metres): the data axes and units are baked into
the offsets, rotations (conjugated, `C R C^T`), rest surface and blend shapes, so no axis node
sits between the armature and the joints. The skin's inverse bind matrices translate by minus
the rest joint positions (rest rotations are the identity, `dynsurf.rig.skeleton`).

Joint names: a humanoid-labelled joint takes the Mixamo name of its label (`Hips`, `Spine`,
`LeftUpLeg`, ...; `MIXAMO_NAMES`): the one naming that Blender's and three.js' retargeting
examples, Unity's Humanoid auto-mapping and Mixamo's own clips all recognise. Other joints keep
their skeleton names (made safe for engines: letters, digits, `_` and `-`, unique).

Every captured motion becomes one animation named after it, one LINEAR keyframe per captured
frame: each joint's local rotation (quaternions, by default normalised int16, which glTF allows
for rotations and morph weights without an extension), the root joint's translation, and the
corrective's per-frame weights on the mesh node (`weights`), each target scaled by the largest
|coefficient| so that the weights stay in [-1, 1] (engines clamp there). So every keyframe is
exactly `Rig.pose_surface(poses)` of that captured frame, up to the quantisation."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from dynsurf.atomic import prepare_output
from dynsurf.bundle import Character
from dynsurf.data.axes import to_y_up
from dynsurf.data.formats.base import UNITS_PER_METRE
from dynsurf.deploy import check_outside_bundle
from dynsurf.deploy.glb import (
    GLTF_KIND,
    character_title,
    gltf_format,
    material,
    vertex_normals,
)
from dynsurf.deploy.gltf_container import (
    ARRAY_BUFFER,
    ELEMENT_ARRAY_BUFFER,
    GltfBuilder,
    index_dtype,
)
from dynsurf.errors import InputError
from dynsurf.rig.rig import Rig
from dynsurf.rig.skeleton import Poses, Skeleton
from dynsurf.values import CAPTURE_FPS

RotationType = Literal["int16", "float32"]
TargetType = Literal["float32", "int16", "int8"]

#: humanoid label (`dynsurf.rig.skeleton.HUMANOID_LABELS`) -> Mixamo joint name
MIXAMO_NAMES: dict[str, str] = {
    "hips": "Hips", "spine": "Spine", "chest": "Spine1", "neck": "Neck", "head": "Head",
    "left_shoulder": "LeftShoulder", "left_upper_arm": "LeftArm",
    "left_lower_arm": "LeftForeArm", "left_hand": "LeftHand",
    "right_shoulder": "RightShoulder", "right_upper_arm": "RightArm",
    "right_lower_arm": "RightForeArm", "right_hand": "RightHand",
    "left_upper_leg": "LeftUpLeg", "left_lower_leg": "LeftLeg", "left_foot": "LeftFoot",
    "left_toes": "LeftToeBase",
    "right_upper_leg": "RightUpLeg", "right_lower_leg": "RightLeg", "right_foot": "RightFoot",
    "right_toes": "RightToeBase",
}
_UNSAFE = re.compile(r"[^A-Za-z0-9_-]")
#: Blender's bone names hold 63 bytes
_MAX_NAME = 60


@dataclass
class RigGltfExport:
    """What `export_rigged_gltf` wrote."""

    paths: list[Path]
    bytes: int
    animations: list[str]
    joints: list[str]
    morph_targets: int
    rotations: str
    targets: str


def joint_node_names(skeleton: Skeleton) -> list[str]:
    """The glTF node name of every joint: the Mixamo name of its humanoid label (chest is
    `Spine` when no joint is labelled spine), else its own name made engine-safe; unique."""
    labels = set(skeleton.labels)
    wanted: list[str | None] = []
    for lab in skeleton.labels:
        if lab == "chest" and "spine" not in labels:
            wanted.append("Spine")
        else:
            wanted.append(MIXAMO_NAMES[lab] if lab else None)
    taken = {w for w in wanted if w}
    out: list[str] = []
    for name, w in zip(skeleton.names, wanted, strict=True):
        if w:
            out.append(w)
            continue
        base = (_UNSAFE.sub("_", name) or "joint")[:_MAX_NAME]
        cand, k = base, 2
        while cand in taken:
            cand, k = f"{base[:_MAX_NAME - 4]}_{k}", k + 1
        taken.add(cand)
        out.append(cand)
    return out


def skin_attributes(index: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """JOINTS_0 `(N, 4)` uint8 and WEIGHTS_0 `(N, 4)` normalised uint16 from skin `index`
    and `weight` (N, K<=4): a joint listed twice merged, unused slots joint 0 weight 0, each
    row summing to exactly 65535 (the rounding remainder on the largest weight)."""
    n, k = index.shape
    idx = np.zeros((n, 4), np.int64)
    w = np.zeros((n, 4), np.float64)
    idx[:, :k] = index
    w[:, :k] = weight
    for a in range(4):
        for b in range(a + 1, 4):
            dup = (idx[:, a] == idx[:, b]) & (w[:, b] > 0)
            w[dup, a] += w[dup, b]
            w[dup, b] = 0.0
    w /= w.sum(axis=1, keepdims=True)
    q = np.rint(w * 65535.0).astype(np.int64)
    top = np.argmax(q, axis=1)
    q[np.arange(n), top] += 65535 - q.sum(axis=1)
    idx[q == 0] = 0
    return idx.astype(np.uint8), q.astype(np.uint16)


def gltf_poses(poses: Poses, C: np.ndarray, metres: float) -> tuple[np.ndarray, np.ndarray]:
    """`poses` in glTF space: local rotations conjugated by the axis rotation `C` (3, 3),
    as `(T, J, 4)` float64 quaternions (x, y, z, w) with each joint's track kept in one
    hemisphere (LINEAR interpolation then takes the short way), and the root `(T, 3)` scaled
    to metres."""
    T, J = poses.num_frames, poses.num_joints
    R = poses.matrices()  # (T, J, 3, 3)
    q = Rotation.from_matrix((C @ R @ C.T).reshape(-1, 3, 3)).as_quat().reshape(T, J, 4)
    for t in range(1, T):
        flip = np.einsum("jc,jc->j", q[t], q[t - 1]) < 0
        q[t, flip] *= -1.0
    return q, metres * poses.root @ C.T


def _rotation_blob(q: np.ndarray, kind: RotationType) -> np.ndarray:
    if kind == "float32":
        return q.astype(np.float32)
    return np.clip(np.rint(q * 32767.0), -32767, 32767).astype(np.int16)


def export_rigged_gltf(
    rig: Rig, faces: np.ndarray, output: str | Path, *, name: str = "character",
    fps: float | None = None, up_axis: str | None = None, units: str | None = None,
    fmt: str | None = None, rotations: RotationType = "int16", targets: TargetType = "float32",
    bundle: str | Path | None = None, overwrite: bool = False,
) -> RigGltfExport:
    """Write `rig` with its surface `faces` (F, 3) as a rigged .glb (or .gltf + .bin):
    skeleton, skin, every captured motion as joint animation, the corrective as animated
    morph targets. `fps`, `up_axis`, `units` default to `rig.meta`'s; `name` names the
    armature (`<name> rig`), mesh and material; `bundle`, when the rig comes from a
    character bundle, is refused as a destination. `targets="int16"|"int8"` stores the morph
    targets quantised (KHR_mesh_quantization, required then): target k normalised by its
    largest displacement `m_k` (metres), its weights `c_k * m_k`, which must stay in [-1, 1]
    (a corrective moving a vertex by more than a metre is refused)."""
    output = Path(output)
    fmt = gltf_format(output, fmt)
    if output.is_dir():
        raise InputError(f"is a directory; give a file name ending .{fmt}", path=output)
    # a .gltf's buffer goes beside it under a name derived from its bytes (write_gltf), so
    # checking the output checks both
    written = [output]
    if bundle is not None:
        check_outside_bundle(output, bundle)
    if rotations not in ("int16", "float32"):
        raise InputError(f"rotations must be int16 or float32, got {rotations!r}")
    if targets not in ("float32", "int16", "int8"):
        raise InputError(f"targets must be float32, int16 or int8, got {targets!r}")
    if fps is None and "fps" not in rig.meta:
        raise InputError("the rig records no frame rate: pass fps")
    # the animation's keyframes are the rig's frames: a capture rate (values.CAPTURE_FPS)
    fps = CAPTURE_FPS.check(fps if fps is not None else rig.meta["fps"], "fps")
    up_axis = str(up_axis or rig.meta.get("up_axis", "y"))
    units = str(units or rig.meta.get("units", "m"))
    faces = np.asarray(faces, np.int64)
    N = rig.num_vertices
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.size == 0:
        raise InputError(f"faces must be (F, 3) triangles, got {faces.shape}")
    if faces.min() < 0 or faces.max() >= N:
        raise InputError(f"faces index vertices outside the rig's {N}")
    if not rig.motions:
        raise InputError("the rig has no captured motion to animate")
    for p in written:
        prepare_output(p, overwrite=overwrite, kind=GLTF_KIND)

    title = character_title(name)
    C = to_y_up(up_axis)
    metres = float(UNITS_PER_METRE.get(units, 1.0))
    sk = rig.skeleton
    J = sk.num_joints
    offsets = metres * sk.offsets @ C.T  # (J, 3)
    rest_joints = metres * sk.rest_positions() @ C.T
    rest = (metres * rig.rest_vertices.astype(np.float64) @ C.T).astype(np.float32)

    b = GltfBuilder()
    doc = b.doc
    doc["asset"]["generator"] = "dynsurf"
    joint_names = joint_node_names(sk)
    first = 1  # node of joint 0; node 0 is the armature
    nodes: list[dict[str, Any]] = [{"name": f"{title} rig", "children": [first]}]
    for j in range(J):
        node: dict[str, Any] = {"name": joint_names[j]}
        if np.any(offsets[j] != 0.0):
            node["translation"] = [float(x) for x in offsets[j]]
        kids = sk.children(j)
        if kids:
            node["children"] = [first + c for c in kids]
        nodes.append(node)
    mesh_node = len(nodes)
    nodes.append({"name": title, "mesh": 0, "skin": 0})

    ibm = np.tile(np.eye(4, dtype=np.float32), (J, 1, 1))
    ibm[:, :3, 3] = -rest_joints
    # glTF matrices are column-major: each 4x4 stored transposed
    ibm_acc = b.accessor(np.ascontiguousarray(ibm.transpose(0, 2, 1)).reshape(J, 16))
    doc["skins"] = [{"name": f"{title} rig", "inverseBindMatrices": ibm_acc,
                     "skeleton": first, "joints": list(range(first, first + J))}]

    jn, wn = skin_attributes(rig.skin.index, rig.skin.weight)
    attrs = {
        "POSITION": b.accessor(rest, target=ARRAY_BUFFER, minmax=True),
        "NORMAL": b.accessor(vertex_normals(rest, faces), target=ARRAY_BUFFER),
        "JOINTS_0": b.accessor(jn, target=ARRAY_BUFFER),
        "WEIGHTS_0": b.accessor(wn, target=ARRAY_BUFFER, normalized=True),
    }
    indices = b.accessor(faces.reshape(-1).astype(index_dtype(N)), target=ELEMENT_ARRAY_BUFFER)
    primitive: dict[str, Any] = {"attributes": attrs, "indices": indices, "mode": 4,
                                 "material": 0}
    mesh: dict[str, Any] = {"name": title, "primitives": [primitive]}

    motions = list(rig.motions)
    coefficients: dict[str, np.ndarray] = {}
    K = 0
    if rig.corrective is not None and len(rig.corrective.basis):
        basis = np.asarray(rig.corrective.basis, np.float64)  # (K, N, 3)
        K = len(basis)
        for m in motions:
            c = np.asarray(rig.corrective.coefficients(rig.motions[m]), np.float64)
            if c.shape != (rig.motions[m].num_frames, K) or not np.isfinite(c).all():
                raise InputError(f"the corrective's coefficients for motion {m!r} are not "
                                 f"finite ({rig.motions[m].num_frames}, {K})")
            coefficients[m] = c
        shapes = (metres * basis) @ C.T  # (K, N, 3) glTF space
        if targets == "float32":  # target k = shape k * max |c_k|: weights in [-1, 1]
            scale = np.max([np.abs(c).max(axis=0) for c in coefficients.values()], axis=0)
            scale[scale == 0] = 1.0
            stored = [(shapes[k] * scale[k]).astype(np.float32) for k in range(K)]
            coefficients = {m: c / scale for m, c in coefficients.items()}
        else:  # normalised ints: target k = shape k / m_k, weights c_k * m_k
            info = np.iinfo(np.int16 if targets == "int16" else np.int8)
            m_k = np.abs(shapes).reshape(K, -1).max(axis=1)
            m_k[m_k == 0] = 1.0
            stored = [np.clip(np.rint(shapes[k] / m_k[k] * info.max), -info.max, info.max)
                      .astype(info.dtype) for k in range(K)]
            coefficients = {m: c * m_k for m, c in coefficients.items()}
            worst = max(float(np.abs(c).max()) for c in coefficients.values())
            if worst > 1.0:
                raise InputError(f"the corrective moves vertices by up to {worst:.3g} m, beyond "
                                 f"what {targets} targets weighted in [-1, 1] hold: export "
                                 "float32 targets")
            doc["extensionsUsed"] = ["KHR_mesh_quantization"]
            doc["extensionsRequired"] = ["KHR_mesh_quantization"]
        primitive["targets"] = [
            {"POSITION": b.accessor(t, target=ARRAY_BUFFER, minmax=True,
                                    normalized=targets != "float32")} for t in stored]
        mesh["weights"] = [0.0] * K
        mesh["extras"] = {"targetNames": [f"corrective_{k}" for k in range(K)]}

    doc["materials"] = [material(f"{title} surface")]
    doc["meshes"] = [mesh]
    doc["nodes"] = nodes
    doc["scenes"] = [{"name": title, "nodes": [0, mesh_node]}]
    doc["scene"] = 0

    anims = []
    for m in motions:
        q, root = gltf_poses(rig.motions[m], C, metres)
        T = len(root)
        t_acc = b.accessor((np.arange(T) / fps).astype(np.float32), minmax=True)
        # one buffer view per clip: the rotation tracks (int16 or float32), then the float
        # root translation and morph weights
        rot = _rotation_blob(q, rotations)  # (T, J, 4)
        floats = [root.astype(np.float32)]
        if K:
            floats.append(coefficients[m].astype(np.float32).reshape(-1))
        rot_view = b.buffer_view(np.ascontiguousarray(rot.transpose(1, 0, 2)).tobytes())
        per_joint = T * 4 * rot.dtype.itemsize
        out_acc = [b.accessor(rot[:, j], view=rot_view, byte_offset=j * per_joint,
                              normalized=rotations == "int16") for j in range(J)]
        float_acc = b.packed_accessors(floats)
        samplers = [{"input": t_acc, "output": o, "interpolation": "LINEAR"}
                    for o in [*out_acc, *float_acc]]
        chans = [{"sampler": j, "target": {"node": first + j, "path": "rotation"}}
                 for j in range(J)]
        chans.append({"sampler": J, "target": {"node": first, "path": "translation"}})
        if K:
            chans.append({"sampler": J + 1, "target": {"node": mesh_node, "path": "weights"}})
        anims.append({"name": m, "samplers": samplers, "channels": chans})
    doc["animations"] = anims
    doc["extras"] = {"dynsurf": {"kind": "rig", "fps": fps, "up_axis": up_axis, "units": units,
                                 "joint_names": list(sk.names), "labels": list(sk.labels)}}
    paths = (b.write_glb(output, overwrite=overwrite) if fmt == "glb"
             else b.write_gltf(output, overwrite=overwrite))
    return RigGltfExport(paths, sum(p.stat().st_size for p in paths), motions, joint_names, K,
                         rotations, targets)


def export_character_rig(character: Character, output: str | Path, *, fmt: str | None = None,
                         rotations: RotationType = "int16", targets: TargetType = "float32",
                         overwrite: bool = False) -> RigGltfExport:
    """`dynsurf export CHAR -o x.glb --rig`: the rig a character bundle carries
    (`character.rig`, from `dynsurf bundle MODEL GRAPH --rig RIG`) as a rigged glTF, named
    after the bundle, in the character's axes, units and frame rate."""
    rig = getattr(character, "rig", None)
    if rig is None:
        raise InputError("the character carries no rig: fit one with `dynsurf rig MODEL -o "
                         "RIG` and bundle it with `dynsurf bundle MODEL GRAPH --rig RIG -o "
                         "CHAR`", path=character.path)
    if not isinstance(rig, Rig):
        raise InputError(f"the character's rig is a {type(rig).__name__}, not a Rig",
                         path=character.path)
    if rig.num_vertices != character.num_vertices:
        raise InputError(f"the rig has {rig.num_vertices} vertices, the character "
                         f"{character.num_vertices}", path=character.path)
    return export_rigged_gltf(
        rig, character.faces, output, name=character.meta.name,
        fps=character.fps, up_axis=character.up_axis, units=character.units, fmt=fmt,
        rotations=rotations, targets=targets, bundle=character.path, overwrite=overwrite)
