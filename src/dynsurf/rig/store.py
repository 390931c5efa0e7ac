"""The Rig on disk: `save_rig`, `load_rig`, `describe_rig` (`dynsurf info RIG`).

Layout (format "dynsurf.rig", version 1)::

    RIG/
      rig.json         joints (name, parent, label), motions (name, frames, offset), counts,
                       fps, up axis, units, topology hash, source model and its content hash,
                       the corrective's parameters, fit figures, and the SHA-256 and byte
                       count of every payload file below
      skeleton.npz     offsets (J, 3) float64
      skin.npz         index (N, K) int32, weight (N, K) float32
      rest.npy         (N, 3) float32 bind-pose surface
      rotations.npz    one (T, J, 4) float64 quaternion array (x, y, z, w) per motion
      roots.npz        one (T, 3) float64 root trajectory per motion
      corrective.npz   basis (K, N, 3) float32 and the regressor's arrays, its parts' region,
                       masks and scales (only with one)

A rig is shared like any artifact, so it is untrusted on open: the manifest's every field is
checked (`dynsurf.manifest`), every payload's size and hash against the manifest before it is
read, every array's shape, dtype and range after; no pickle, no path outside the directory.
Writing is atomic, and `overwrite` replaces only another rig."""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf.artifacts import RIG
from dynsurf.atomic import atomic_dir, atomic_write_json, replaceable
from dynsurf.errors import DynsurfError, FormatError
from dynsurf.manifest import (
    FPS,
    UNITS,
    UP_AXIS,
    Anything,
    CaptureManifest,
    DictOf,
    Int,
    JsonObject,
    ListOf,
    Name,
    Nullable,
    Num,
    Obj,
    RelPath,
    Str,
    check_offsets,
    check_tree,
    contained,
    load_npy,
    load_npz,
    read_manifest,
    save_npz,
)
from dynsurf.rig.corrective import MAX_COMPONENTS, CorrectiveParams, PoseCorrective
from dynsurf.rig.corrective import STORED_KINDS as CORRECTIVE_KINDS
from dynsurf.rig.rig import Rig, RigFields
from dynsurf.rig.skeleton import (
    HUMANOID_LABELS,
    MAX_INFLUENCES,
    MAX_JOINTS,
    Poses,
    Skeleton,
    SkinWeights,
)
from dynsurf.version import __version__

MANIFEST = RIG.manifest
#: the optional payload file (a rig fitted without a corrective has none)
CORRECTIVE_FILE = "corrective.npz"
#: the payload files every rig has
PAYLOAD = tuple(f for f in RIG.payload if f != CORRECTIVE_FILE)
#: what `overwrite` may replace: only another rig (or an empty directory)
KIND = replaceable(RIG)

_SHA256 = Str(pattern=re.compile(r"^[0-9a-f]{64}$"))
#: a joint name: printable, no control characters (it is a glTF node name, never a path)
_JOINT_NAME = Str(pattern=re.compile(r"^[^\x00-\x1f\x7f]{1,200}$"), max_len=200)

SCHEMA = Obj(
    required={
        "joints": ListOf(Obj(required={"name": _JOINT_NAME, "parent": Int(lo=-1,
                                                                          hi=MAX_JOINTS),
                                       "label": Str(choices=("", *HUMANOID_LABELS))}),
                         lo=1, hi=MAX_JOINTS, unique="name"),
        "motions": ListOf(Obj(required={"name": Name, "frames": Int(lo=1), "offset": Int()}),
                          lo=0, unique="name"),
        "num_vertices": Int(lo=1),
        "influences": Int(lo=1, hi=MAX_INFLUENCES),
        "fps": FPS,
        "up_axis": UP_AXIS,
        "units": UNITS,
        "topology_hash": Str(max_len=200),
        "corrective": Nullable(Obj(required={
            "kind": Str(choices=CORRECTIVE_KINDS), "components": Int(lo=1, hi=MAX_COMPONENTS),
            "sigma": Num(positive=True), "fade_near": Num(positive=True),
            "fade_far": Num(positive=True)}, optional={"figures": DictOf(Anything)})),
        "files": DictOf(Obj(required={"sha256": _SHA256, "bytes": Int(hi=2**62)}),
                        key=RelPath),
    },
    optional={
        "written_by": Str(max_len=200),
        "source": DictOf(Anything),
        "figures": DictOf(Anything),
    },
)


@dataclass(frozen=True, eq=False)
class RigMeta(CaptureManifest):
    """rig.json after its check (`read_rig_manifest`), typed."""

    #: one {"name", "parent", "label"} per joint, parents first
    joints: tuple[Mapping[str, Any], ...]
    influences: int
    #: the corrective's parameters (kind, components, sigma, fades), None without one
    corrective: CorrectiveParams | None
    #: payload file -> {"sha256", "bytes"}
    files: Mapping[str, Mapping[str, Any]]

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> RigMeta:
        """From a rig.json whose every field the schema checked."""
        return cls(**cls.capture_fields(d), joints=tuple(d["joints"]),
                   influences=int(d["influences"]), corrective=d["corrective"],
                   files=d["files"])


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ---------------------------------------------------------------------------- writing
def save_rig(rig: Rig, out: str | Path, *, overwrite: bool = False) -> Path:
    """Write `rig` as the rig directory `out` (atomically; `overwrite` replaces only another
    rig). `rig.meta` supplies fps, up_axis, units, topology_hash, source and figures."""
    out = Path(out)
    meta = rig.meta
    names = list(rig.motions)
    sk = rig.skeleton
    corrective = rig.corrective
    if corrective is not None and not isinstance(corrective, PoseCorrective):
        raise FormatError(f"cannot store a corrective of type {type(corrective).__name__}: "
                          "a rig stores a PoseCorrective (dynsurf.rig.corrective)")
    with atomic_dir(out, overwrite=overwrite, kind=KIND) as tmp:
        save_npz(tmp / "skeleton.npz", {"offsets": sk.offsets.astype(np.float64)})
        save_npz(tmp / "skin.npz", {"index": rig.skin.index.astype(np.int32),
                                    "weight": rig.skin.weight.astype(np.float32)})
        np.save(tmp / "rest.npy", rig.rest_vertices.astype(np.float32))
        save_npz(tmp / "rotations.npz", {n: rig.motions[n].rotations for n in names})
        save_npz(tmp / "roots.npz", {n: rig.motions[n].root for n in names})
        if corrective is not None:
            save_npz(tmp / CORRECTIVE_FILE, corrective.to_arrays())
        files = {p.name: {"sha256": _sha256(p), "bytes": p.stat().st_size}
                 for p in sorted(tmp.iterdir()) if p.is_file()}
        offsets, motions = 0, []
        for n in names:
            motions.append({"name": n, "frames": rig.motions[n].num_frames, "offset": offsets})
            offsets += rig.motions[n].num_frames
        manifest = {
            "format": RIG.format,
            "version": RIG.version,
            "written_by": f"dynsurf {__version__}",
            "joints": [{"name": sk.names[j], "parent": int(sk.parents[j]),
                        "label": sk.labels[j]} for j in range(sk.num_joints)],
            "motions": motions,
            "num_vertices": rig.num_vertices,
            "influences": int(rig.skin.index.shape[1]),
            "fps": float(meta.get("fps", 30.0)),
            "up_axis": str(meta.get("up_axis", "y")),
            "units": str(meta.get("units", "m")),
            "topology_hash": str(meta.get("topology_hash", "")),
            "corrective": None if corrective is None else _json_safe(corrective.params()),
            "source": _json_safe(meta.get("source", {})),
            "figures": _json_safe(meta.get("figures", {})),
            "files": files,
        }
        atomic_write_json(tmp / MANIFEST, manifest)
    return out


def _json_safe(v: Any) -> Any:
    """`v` with numpy scalars/arrays turned into JSON numbers/lists and non-finite floats
    into None (the manifest refuses NaN)."""
    if isinstance(v, dict):
        return {str(k): _json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_safe(x) for x in v]
    if isinstance(v, np.ndarray):
        return _json_safe(v.tolist())
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


# ---------------------------------------------------------------------------- reading
def read_rig_manifest(path: str | Path) -> RigMeta:
    """rig.json with format, version and every field checked (nothing else read), as the
    typed `RigMeta` (which also reads as the JSON object)."""
    path = Path(path)
    m = read_manifest(path, RIG, schema=SCHEMA)
    check_offsets(m["motions"], "motions", path / MANIFEST)
    jpath = path / MANIFEST
    for j, joint in enumerate(m["joints"]):
        if (j == 0) != (joint["parent"] == -1) or joint["parent"] >= j:
            raise FormatError(f"{jpath}: malformed {MANIFEST}: joints[{j}].parent is "
                              f"{joint['parent']}: joints must be in topological order (only "
                              "the first is the root, each parent before its children)")
    return RigMeta.from_json(m)


def verify_rig_files(path: Path, manifest: RigMeta) -> None:
    """The rig holds exactly the payload its manifest lists (no link, nothing unlisted), each
    file with the recorded size and SHA-256."""
    files = manifest.files
    present = set(check_tree(path)) - {MANIFEST}
    unlisted = sorted(present - set(files))
    if unlisted:
        raise FormatError(f"{path / unlisted[0]}: not listed in {MANIFEST} (refused: an "
                          "unlisted file would be loaded unverified)")
    needed = [*PAYLOAD, *([CORRECTIVE_FILE] if manifest.corrective is not None else [])]
    for rel in needed:
        if rel not in files:
            raise FormatError(f"{path / MANIFEST}: does not list {rel!r}, a file this rig needs")
    for rel, rec in files.items():
        p = contained(path, rel)
        if not p.is_file():
            raise FormatError(f"{p}: missing from the rig")
        if p.stat().st_size != rec["bytes"]:
            raise FormatError(f"{p}: {p.stat().st_size} bytes, the rig recorded "
                              f"{rec['bytes']} (truncated or modified)")
        if _sha256(p) != rec["sha256"]:
            raise FormatError(f"{p}: SHA-256 does not match {MANIFEST} (file corrupt or "
                              "modified)")


def _array(arrays: dict[str, np.ndarray], key: str, file: Path, shape: tuple[int, ...],
           kinds: str) -> np.ndarray:
    a = arrays[key]
    if a.shape != shape or a.dtype.kind not in kinds:
        raise FormatError(f"{file}: {key!r} is {a.shape} {a.dtype}, expected {shape} of kind "
                          f"{kinds}")
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise FormatError(f"{file}: {key!r} holds NaN or infinite values")
    return a


def load_rig(path: str | Path) -> Rig:
    """Open a rig directory: manifest checked, every payload's size and hash verified, then
    every array's shape, dtype and range (a FormatError naming the file, never a crash
    later)."""
    path = Path(path)
    m = read_rig_manifest(path)
    verify_rig_files(path, m)
    J, N, K = len(m.joints), m.num_vertices, m.influences
    f = contained(path, "skeleton.npz")
    offsets = _array(load_npz(f, ["offsets"]), "offsets", f, (J, 3), "f")
    try:
        skeleton = Skeleton(tuple(j["name"] for j in m["joints"]),
                            np.array([j["parent"] for j in m["joints"]], dtype=np.int64),
                            offsets.astype(np.float64), tuple(j["label"] for j in m["joints"]))
    except DynsurfError as e:
        raise FormatError(f"{path / MANIFEST}: bad skeleton: {e}") from None
    f = contained(path, "skin.npz")
    s = load_npz(f, ["index", "weight"])
    try:
        skin = SkinWeights(_array(s, "index", f, (N, K), "iu"), _array(s, "weight", f, (N, K),
                                                                          "f"))
        skin.check_joints(J)
    except FormatError as e:
        raise FormatError(f"{f}: {e}") from None
    f = contained(path, "rest.npy")
    rest = _array({"rest": load_npy(f)}, "rest", f, (N, 3), "f")
    motions: dict[str, Poses] = {}
    names = [x["name"] for x in m["motions"]]
    fr = contained(path, "rotations.npz")
    fo = contained(path, "roots.npz")
    rots = load_npz(fr, names)
    roots = load_npz(fo, names)
    for x in m["motions"]:
        n, T = x["name"], int(x["frames"])
        q = _array(rots, n, fr, (T, J, 4), "f")
        r = _array(roots, n, fo, (T, 3), "f")
        try:
            motions[n] = Poses(q, r)
        except FormatError as e:
            raise FormatError(f"{fr}: motion {n!r}: {e}") from None
    corrective = None
    if m.corrective is not None:
        f = contained(path, CORRECTIVE_FILE)
        arrays = load_npz(f)
        # the parts (region, masks, scales) are absent from a rig of one part (older files)
        for k in ("basis", "centres", "rbf_weights", "linear_weights", "lo", "hi"):
            if k not in arrays:
                raise FormatError(f"{f}: no array {k!r}")
        kc = int(m.corrective["components"])
        _array(arrays, "basis", f, (kc, N, 3), "f")
        feats = 9 * (J - 1)
        c = arrays["centres"]
        if c.ndim != 2 or c.shape[1] != feats:
            raise FormatError(f"{f}: 'centres' is {c.shape}, expected (M, {feats}) for {J} "
                              "joints")
        try:
            corrective = PoseCorrective.from_arrays(arrays, m.corrective)
        except FormatError as e:
            raise FormatError(f"{f}: {e}") from None
    meta: RigFields = {"fps": m.fps, "up_axis": m.up_axis, "units": m.units,
                       "topology_hash": m.topology_hash, "source": dict(m.get("source", {})),
                       "figures": dict(m.get("figures", {}))}
    try:
        return Rig(skeleton, skin, rest, motions, corrective, meta)
    except FormatError as e:
        raise FormatError(f"{path}: {e}") from None


def describe_rig(path: str | Path) -> JsonObject:
    """`dynsurf info RIG`: joints with hierarchy and labels, motions, vertices, influences,
    corrective size and kind, fit figures. The whole rig is loaded (so `info` on a corrupt
    rig fails like loading it would)."""
    path = Path(path)
    rig = load_rig(path)
    m = read_rig_manifest(path)
    sk = rig.skeleton
    depth = [0] * sk.num_joints
    for j in range(1, sk.num_joints):
        depth[j] = depth[int(sk.parents[j])] + 1
    cor = m["corrective"]
    size = sum(int(r["bytes"]) for r in m["files"].values())
    return {
        "kind": "rig",
        "path": str(path),
        "format_version": m["version"],
        "written_by": m.get("written_by"),
        "joints": sk.num_joints,
        "hierarchy": [{"joint": sk.names[j], "parent": (sk.names[int(sk.parents[j])]
                                                        if j else None),
                       "depth": depth[j], "label": sk.labels[j] or None}
                      for j in range(sk.num_joints)],
        "humanoid_labels": len(sk.labelled()),
        "vertices": rig.num_vertices,
        "influences": m["influences"],
        "topology_hash": m["topology_hash"],
        "fps": m["fps"],
        "up_axis": m["up_axis"],
        "units": m["units"],
        "motions": [{"name": x["name"], "frames": x["frames"],
                     "seconds": round(int(x["frames"]) / float(m["fps"]), 3)}
                    for x in m["motions"]],
        "corrective": None if cor is None else {
            "kind": cor["kind"], "components": cor["components"],
            "bytes": int(m["files"].get(CORRECTIVE_FILE, {}).get("bytes", 0)),
            "chosen_by": (cor.get("figures") or {}).get("validation_rms")},
        "figures": m.get("figures", {}),
        "source": m.get("source", {}),
        "size_bytes": size,
        "verified": "every payload file's size and SHA-256",
    }
