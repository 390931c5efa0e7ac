"""The Character bundle: the one deployable artifact that animates a character without the
dataset (codec decoder + latents + faces + root trajectories + motion graph + metadata).

Layout (format "dynsurf.character", version 1)::

    CHARACTER/
      character.json   motions, fps, up axis, units, sizes, codec, provenance, and the SHA-256
                       and byte count of every payload file below
      codec/           the model's codec files, byte for byte (an `encoder*` file among
                       them is counted apart from the decoder's size)
      latents.npz      one (T, d) float32 array per motion
      roots.npz        one (T, 3) float32 root trajectory per motion
      faces.npy        (F, 3) uint16 (int32 for 65,536 vertices or more)
      graph/           the motion graph's files, as `dynsurf graph` wrote them
      rig/             (optional) the character's rig, as `dynsurf rig` wrote it
                       (dynsurf.rig.store): skeleton, skin, captured poses, corrective

Writing is atomic. Loading checks the format and version first, then every payload file's
hash, so a truncated or tampered bundle is refused with the file named."""

from __future__ import annotations

import hashlib
import re
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from dynsurf.artifacts import CHARACTER, GRAPH
from dynsurf.atomic import atomic_dir, atomic_write_json, prepare_output, replaceable
from dynsurf.codec.base import Codec
from dynsurf.codec.registry import CODECS
from dynsurf.errors import FormatError, InputError, InvalidValueError, TopologyMismatchError
from dynsurf.graph.motion_graph import MotionGraph
from dynsurf.graph.store import load_graph
from dynsurf.identity import model_content_hash
from dynsurf.manifest import (
    FPS,
    UNITS,
    UP_AXIS,
    Anything,
    CaptureFacade,
    CaptureManifest,
    DictOf,
    Int,
    JsonObject,
    ListOf,
    Name,
    Nullable,
    Obj,
    RelPath,
    Str,
    check_offsets,
    check_tree,
    contained,
    load_motion_arrays,
    load_npy,
    save_npz,
)
from dynsurf.manifest import read_manifest as _read_manifest
from dynsurf.model.store import Model, load_codec_dir, load_model
from dynsurf.rig.rig import Rig
from dynsurf.rig.skeleton import Poses
from dynsurf.rig.store import MANIFEST as RIG_MANIFEST
from dynsurf.rig.store import load_rig, read_rig_manifest
from dynsurf.version import __version__

CHARACTER_VERSION = CHARACTER.version
MANIFEST = CHARACTER.manifest
#: what `overwrite` may replace: only another character (or an empty directory)
KIND = replaceable(CHARACTER)

#: payload files every bundle has (besides the codec's files under codec/)
REQUIRED_FILES = ("latents.npz", "roots.npz", "faces.npy", "graph/graph.json", "graph/graph.npz")

_SHA256 = Str(pattern=re.compile(r"[0-9a-f]{64}"))  # fullmatch
#: every character.json field the code reads, checked on open (dynsurf.manifest)
SCHEMA = Obj(
    required={
        "motions": ListOf(Obj(required={"name": Name, "frames": Int(lo=1), "offset": Int()}),
                          lo=1, unique="name"),
        "fps": FPS,
        "up_axis": UP_AXIS,
        "codec": Obj(required={"name": Str(max_len=100)}, optional={"config": DictOf()}),
        "files": DictOf(Obj(required={"sha256": _SHA256, "bytes": Int(hi=2**62)},
                            optional={"role": Str(max_len=100)}), key=RelPath),
        "num_vertices": Int(lo=1),
        "latent_dim": Int(lo=1, hi=1 << 20),
        "topology_hash": Str(max_len=200),
    },
    optional={
        "written_by": Str(max_len=200),
        "name": Str(max_len=1000),
        "units": UNITS,
        "num_faces": Int(),
        "graph": DictOf(Anything),
        "source": DictOf(Anything),
        "sizes": DictOf(Nullable(Int(hi=2**62))),
        "rig": DictOf(Anything),
    },
)

#: which size bucket each payload belongs to (for `dynsurf info`)
_ROLES = {"codec": "decoder", "latents.npz": "latents", "roots.npz": "roots",
          "faces.npy": "faces", "graph": "graph", "rig": "rig"}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _role(rel: str) -> str:
    head, _, rest = rel.partition("/")
    if head == "codec" and rest.startswith("encoder"):
        return "encoder"  # shipped only because the codec's `load` wants it; not decoder size
    return _ROLES.get(head, "other")


def _dir_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


class _FileRecord(TypedDict):
    """One payload file's entry in character.json `files`."""

    sha256: str
    bytes: int
    role: str


@dataclass(frozen=True, eq=False)
class CharacterMeta(CaptureManifest):
    """character.json after its check (`read_manifest`), typed. The capture rate is `fps`
    alone: the copies beside it must agree (`load_character`)."""

    name: str
    codec_name: str
    codec_config: Mapping[str, Any]
    latent_dim: int
    #: payload path -> {"sha256", "bytes", "role"}
    files: Mapping[str, Mapping[str, Any]]
    #: bytes per role (decoder, latents, graph, ...; `total_bytes`), as recorded
    sizes: Mapping[str, int | None]

    @classmethod
    def from_json(cls, d: Mapping[str, Any], path: Path) -> CharacterMeta:
        """From a character.json whose every field the schema checked (`path`: its bundle,
        whose folder name is the name of a bundle that records none)."""
        return cls(**cls.capture_fields(d), name=str(d.get("name") or path.name),
                   codec_name=str(d["codec"]["name"]), codec_config=d["codec"].get("config", {}),
                   latent_dim=int(d["latent_dim"]), files=d["files"], sizes=d.get("sizes", {}))


@dataclass
class Character(CaptureFacade):
    """A loaded bundle: everything the Player needs (it implements
    `dynsurf.contracts.PlayableCharacter`, the contract the Player, viewer and exporters
    read)."""

    path: Path
    meta: CharacterMeta
    codec: Codec
    latents: dict[str, np.ndarray]  # motion -> (T, d) float32
    roots: dict[str, np.ndarray]  # motion -> (T, 3) float32
    faces: np.ndarray  # (F, 3) int32
    graph: MotionGraph
    rig: Rig | None = None  # the skeleton, when the bundle was made with `--rig`

    @property
    def motions(self) -> list[str]:
        return self.meta.motion_names

    @property
    def latent_dim(self) -> int:
        return self.meta.latent_dim

    def frames(self, motion: str) -> int:
        return int(self.latents[motion].shape[0])

    def all_latents(self) -> np.ndarray:
        """`(total, d)` float32 latents in global node order."""
        return np.concatenate([self.latents[m] for m in self.motions], axis=0)

    def all_roots(self) -> np.ndarray:
        """`(total, 3)` float32 root positions in global node order."""
        return np.concatenate([self.roots[m] for m in self.motions], axis=0)

    def pose_surface(self, rotations: np.ndarray, root: np.ndarray) -> np.ndarray:
        """The character's surface for a skeletal pose: `rotations` (T, J, 4) local joint
        quaternions (x, y, z, w) on the rig's skeleton, `root` (T, 3) world root positions ->
        world vertices `(T, N, 3)` float32 (skinning plus the corrective, `Rig.pose_surface`).
        """
        if self.rig is None:
            raise InputError("this character has no rig (bundle it with `dynsurf bundle "
                             "MODEL GRAPH --rig RIG`)", path=self.path)
        poses = Poses(rotations, root)
        if poses.num_joints != self.rig.skeleton.num_joints:
            raise InvalidValueError(f"rotations are for {poses.num_joints} joints, this "
                                    f"character's skeleton has {self.rig.skeleton.num_joints}")
        return self.rig.pose_surface(poses)


if TYPE_CHECKING:
    from dynsurf.contracts import PlayableCharacter

    def _meets_the_contract(c: Character) -> PlayableCharacter:
        """mypy checks here that a loaded bundle, its graph (`MotionGraph`) and its codec
        (`Codec`) satisfy the protocols the Player and the viewer are typed against."""
        return c


# ---------------------------------------------------------------------------- writing
def check_graph_matches(model: Model, graph: MotionGraph, graph_path: Path) -> None:
    """Refuse a graph built from another model / topology: its motions, frame counts and (when
    recorded) topology hash and source content hash must be the model's. `graph` is the
    loaded graph (its graph.json already checked by `load_graph`); the model's content hash
    is read from its files (`identity.model_content_hash`), nothing is loaded again."""
    recorded = graph.meta.get("source")
    src: Mapping[str, Any] = recorded if isinstance(recorded, dict) else {}
    topo = src.get("topology_hash") or graph.meta.get("topology_hash")
    if topo and topo != model.topology_hash:
        raise TopologyMismatchError(
            f"this graph was built for topology {topo}, model {model.path} has "
            f"{model.topology_hash}: rebuild the graph from this model (`dynsurf graph`)",
            path=graph_path,
        )
    content = src.get("content_hash")
    if src.get("kind") == "model" and content and model_content_hash(model.path) != content:
        raise InputError(
            f"this graph was built from another model ({src.get('path')}, content "
            f"{content}), not {model.path}: rebuild the graph from this model",
            path=graph_path,
        )
    trained_on = model.meta.get("dataset")
    trained_hash = trained_on.get("content_hash") if isinstance(trained_on, dict) else None
    if src.get("kind") == "dataset" and content and trained_hash and content != trained_hash:
        raise InputError(
            f"this graph was built from another dataset ({src.get('path')}, content "
            f"{content}) than model {model.path} was trained on (content "
            f"{trained_hash}): rebuild the graph from this model", path=graph_path)
    if not _same_rate(float(graph.fps), float(model.fps)):
        raise InputError(
            f"this graph is at {graph.fps:g} fps, model {model.path} at {model.fps:g} fps: "
            "rebuild the graph from this model", path=graph_path)
    names = list(graph.motions)
    if names != list(model.motion_names):
        raise InputError(
            f"the graph's motions {names} differ from model {model.path} motions "
            f"{model.motion_names}: rebuild the graph from this model",
            path=graph_path,
        )
    offsets = model.frame_offsets()
    total = sum(len(model.latents[n]) for n in names)
    if dict(graph.offsets) != offsets or int(graph.num_nodes) != total:
        raise InputError(
            f"graph has {graph.num_nodes} nodes (offsets {dict(graph.offsets)}), model "
            f"{model.path} has {total} frames (offsets {offsets}): rebuild the graph",
            path=graph_path,
        )


def check_rig_matches(model: Model, rig: Rig, rig_path: Path) -> None:
    """Refuse a rig fitted to another model: its topology hash, vertex count, motions and
    frame counts must be the model's, and (when recorded) the model content hash it was
    fitted from."""
    meta = rig.meta
    if meta.get("topology_hash") != model.topology_hash or rig.num_vertices != \
            model.num_vertices:
        raise TopologyMismatchError(
            f"this rig was fitted to topology {meta.get('topology_hash')} "
            f"({rig.num_vertices} vertices), model {model.path} has {model.topology_hash} "
            f"({model.num_vertices}): fit a rig to this model (`dynsurf rig`)", path=rig_path)
    src = meta.get("source")
    content = src.get("content_hash") if isinstance(src, dict) else None
    if content and isinstance(src, dict) and src.get("kind") == "model" and \
            model_content_hash(model.path) != content:
        raise InputError(f"this rig was fitted to another model ({src.get('path')}, content "
                         f"{content}), not {model.path}: fit a rig to this model "
                         "(`dynsurf rig`)", path=rig_path)
    ours = {n: len(model.latents[n]) for n in model.motion_names}
    theirs = {n: p.num_frames for n, p in rig.motions.items()}
    if list(theirs) != list(ours) or theirs != ours:
        raise InputError(f"the rig's motions {theirs} differ from model {model.path} motions "
                         f"{ours}: fit a rig to this model (`dynsurf rig`)", path=rig_path)


def build_bundle(
    model_path: str | Path, graph_path: str | Path, out: str | Path, *, overwrite: bool = False,
    rig: str | Path | None = None,
) -> Path:
    """Write a Character bundle from a model, a motion graph built from that model and
    (optionally) a rig fitted to it: each is opened (and checked) once here, then
    `write_bundle` writes it."""
    model_path, graph_path, out = Path(model_path), Path(graph_path), Path(out)
    prepare_output(out, overwrite=overwrite, kind=KIND)
    model = load_model(model_path)
    graph = load_graph(graph_path)
    return write_bundle(model, graph, graph_path, out, overwrite=overwrite, rig_path=rig)


@dataclass(frozen=True)
class BundleResult:
    """What `make_bundle` wrote, as `dynsurf bundle` prints it: the motions, their frames
    and the bundle's bytes by part (`rig_bytes` 0 without a rig; `encoder_bytes` the encoder
    file a codec also needs to load, 0 for one that needs none)."""

    path: Path
    motions: tuple[str, ...]
    frames: int
    total_bytes: int
    decoder_bytes: int
    latent_bytes: int
    graph_bytes: int
    faces_bytes: int
    root_bytes: int
    rig_bytes: int
    encoder_bytes: int

    @classmethod
    def of(cls, path: Path) -> BundleResult:
        """The figures of the bundle at `path`, read through its one check (`describe`)."""
        d = describe(path)
        s = {k: int(v or 0) for k, v in d["sizes"].items()}
        return cls(path, tuple(m["name"] for m in d["motions"]), int(d["frames"]),
                   s["total_bytes"], s["decoder_bytes"], s["latent_bytes"], s["graph_bytes"],
                   s["faces_bytes"], s["root_bytes"], s["rig_bytes"], s["encoder_bytes"])


def make_bundle(model: str | Path, graph: str | Path, out: str | Path, *,
                rig: str | Path | None = None, overwrite: bool = False) -> BundleResult:
    """The bundle stage as one call (`dynsurf bundle`): `build_bundle`, then the written
    bundle's figures."""
    return BundleResult.of(build_bundle(model, graph, out, overwrite=overwrite, rig=rig))


def write_bundle(model: Model, graph: MotionGraph, graph_path: str | Path, out: str | Path, *,
                 overwrite: bool = False, rig_path: str | Path | None = None) -> Path:
    """Write a Character bundle from a loaded `model` and the `graph` loaded from the graph
    directory `graph_path` (whose two files are shipped byte for byte). The graph must have
    been built from this model (`check_graph_matches`); the model's codec files are shipped
    byte for byte too, and the shipped decoder must decode like the model's. With
    `rig_path`, that rig directory (checked: `load_rig`, `check_rig_matches`) is shipped
    byte for byte as `rig/`."""
    graph_path, out = Path(graph_path), Path(out)
    prepare_output(out, overwrite=overwrite, kind=KIND)
    check_graph_matches(model, graph, graph_path)
    rig = None
    if rig_path is not None:
        rig_path = Path(rig_path)
        rig = load_rig(rig_path)
        check_rig_matches(model, rig, rig_path)
    names = list(model.motion_names)
    offsets = model.frame_offsets()
    with atomic_dir(out, overwrite=overwrite, kind=KIND) as tmp:
        # the model's codec files verbatim (checked free of links when the model was loaded;
        # an `encoder*` file among them is accounted apart from the decoder, `_role`)
        shutil.copytree(contained(model.path, "codec"), tmp / "codec")
        save_npz(tmp / "latents.npz", {n: model.latents[n].astype(np.float32) for n in names})
        save_npz(tmp / "roots.npz", {n: model.roots[n].astype(np.float32) for n in names})
        # the smallest index type that holds every vertex (uint16 below 65,536 vertices):
        # faces are otherwise the largest file of a small character
        index_type = np.uint16 if int(model.faces.max(initial=0)) < 2**16 else np.int32
        np.save(tmp / "faces.npy", np.ascontiguousarray(model.faces, index_type))
        # exactly the graph's two files (copytree would follow a symbolic link planted in
        # a shared graph directory and ship whatever it points at)
        (tmp / "graph").mkdir()
        for name in ("graph.json", "graph.npz"):
            shutil.copyfile(contained(graph_path, name), tmp / "graph" / name)
        if rig_path is not None:  # exactly the files its manifest lists, verified above
            (tmp / "rig").mkdir()
            for name in (RIG_MANIFEST, *read_rig_manifest(rig_path)["files"]):
                shutil.copyfile(contained(rig_path, name), tmp / "rig" / name)
        # the decoder as shipped must decode exactly like the model's codec
        shipped = load_codec_dir(model.codec_name, tmp / "codec")
        probe = model.latents[names[0]][:2]
        if not np.allclose(shipped.decode(probe), model.codec.decode(probe), atol=1e-5):
            raise FormatError(
                f"codec {model.codec_name!r}: the decoder files it saved do not reproduce its "
                "decoding (save/load mismatch)"
            )
        files: dict[str, _FileRecord] = {}
        for p in sorted(q for q in tmp.rglob("*") if q.is_file()):
            rel = p.relative_to(tmp).as_posix()
            files[rel] = {"sha256": _sha256(p), "bytes": p.stat().st_size, "role": _role(rel)}
        by_role: dict[str, int] = {}
        for f in files.values():
            by_role[f["role"]] = by_role.get(f["role"], 0) + f["bytes"]
        sizes = {
            "decoder_bytes": by_role.get("decoder", 0),
            "decoder_parameter_bytes": int(model.codec.nbytes()),
            "latent_bytes": by_role.get("latents", 0),
            "graph_bytes": by_role.get("graph", 0),
            "faces_bytes": by_role.get("faces", 0),
            "root_bytes": by_role.get("roots", 0),
            "encoder_bytes": by_role.get("encoder", 0),
            "rig_bytes": by_role.get("rig", 0),
        }
        sizes["total_bytes"] = sum(f["bytes"] for f in files.values())
        sizes["encoder_bytes_not_shipped"] = max(
            0, _dir_bytes(model.path / "codec") - by_role.get("decoder", 0)
            - by_role.get("encoder", 0))
        mj = model.meta
        manifest = {
            "format": CHARACTER.format,
            "version": CHARACTER.version,
            "written_by": f"dynsurf {__version__}",
            "name": out.name,
            "motions": [
                {"name": n, "frames": int(len(model.latents[n])), "offset": int(offsets[n])}
                for n in names
            ],
            "fps": float(model.fps),
            "up_axis": model.up_axis,
            "units": model.units,
            "num_vertices": int(model.num_vertices),
            "num_faces": int(len(model.faces)),
            "topology_hash": model.topology_hash,
            "latent_dim": int(model.latent_dim),
            "codec": {"name": model.codec_name, "config": mj["codec"].get("config", {})},
            "graph": {"nodes": int(graph.num_nodes), "fps": float(graph.fps)},
            "source": {
                "model": str(model.path.resolve()),
                "graph": str(graph_path.resolve()),
                "dataset": mj.get("dataset", {}),
            },
            "sizes": sizes,
            "files": files,
        }
        if rig is not None:
            manifest["rig"] = {
                "joints": rig.skeleton.num_joints, "labelled": len(rig.skeleton.labelled()),
                "corrective": None if rig.corrective is None else
                int(rig.corrective.basis.shape[0]),
                "source": str(Path(rig_path or "").resolve())}
        atomic_write_json(tmp / MANIFEST, manifest)
    return out


# ---------------------------------------------------------------------------- reading
def read_manifest(path: str | Path) -> CharacterMeta:
    """character.json, with format, version and every field checked (nothing else loaded),
    as the typed `CharacterMeta` (which also reads as the JSON object)."""
    path = Path(path)
    m = _read_manifest(path, CHARACTER, schema=SCHEMA)
    check_offsets(m["motions"], "motions", path / MANIFEST)
    return CharacterMeta.from_json(m, path)


def verify_files(path: Path, manifest: CharacterMeta, *, hashes: bool = True) -> None:
    """The bundle holds exactly the payload its manifest lists, each file inside the bundle
    (no `..`, absolute path or symbolic link), with the recorded size and (with `hashes`)
    SHA-256. A file present but not listed, or one the loader needs but the manifest does not
    list, is refused: nothing is loaded unverified."""
    files = manifest.files
    present = set(check_tree(path)) - {MANIFEST}
    unlisted = sorted(present - set(files))
    if unlisted:
        raise FormatError(f"{path / unlisted[0]}: not listed in {MANIFEST} (refused: an "
                          "unlisted file would be loaded unverified)")
    needed = [r for r in REQUIRED_FILES if r not in files]
    if not any(r.startswith("codec/") for r in files):
        needed.append("codec/")
    if needed:
        raise FormatError(f"{path / MANIFEST}: does not list {needed[0]!r}, a file every "
                          "character needs")
    for rel, info in files.items():
        p = contained(path, rel)
        if not p.is_file():
            raise FormatError(f"{p}: missing from the character bundle")
        if p.stat().st_size != info["bytes"]:
            raise FormatError(
                f"{p}: {p.stat().st_size} bytes, the bundle recorded {info['bytes']} "
                "(truncated or modified)"
            )
        if hashes and _sha256(p) != info["sha256"]:
            raise FormatError(f"{p}: SHA-256 does not match the bundle manifest (file corrupt "
                              "or modified)")



def load_character(path: str | Path, *, verify: bool = True) -> Character:
    """Open a bundle: version and manifest check, containment and integrity check (sizes,
    and with `verify` the SHA-256 hashes), then codec, arrays and graph."""
    path = Path(path)
    m = read_manifest(path)
    verify_files(path, m, hashes=verify)
    names = m.motion_names
    frames = {x.name: x.frames for x in m.motions}
    d, n_v = m.latent_dim, m.num_vertices
    if m.codec_name not in CODECS:
        raise FormatError(f"{path / MANIFEST}: codec {m.codec_name[:100]!r} is not one "
                          f"this dynsurf has (available: {', '.join(CODECS)})")
    codec = load_codec_dir(m.codec_name, contained(path, "codec"))
    if codec.latent_dim != d or codec.num_vertices != n_v:
        raise FormatError(f"{path / 'codec'}: decoder (latent {codec.latent_dim}, "
                          f"{codec.num_vertices} vertices) disagrees with {MANIFEST}")
    latents = load_motion_arrays(path / "latents.npz", {n: (frames[n], d) for n in names})
    roots = load_motion_arrays(path / "roots.npz", {n: (frames[n], 3) for n in names})
    faces = load_npy(path / "faces.npy")
    if (faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype.kind not in "iu"
            or faces.size and (int(faces.min()) < 0 or int(faces.max()) >= n_v)):
        raise FormatError(f"{path / 'faces.npy'}: not (F, 3) indices below {n_v}")
    faces = faces.astype(np.int32)
    graph = load_graph(contained(path, "graph"))
    if list(graph.motions) != names or int(graph.num_nodes) != sum(frames.values()):
        raise FormatError(f"{path / 'graph'}: graph motions/nodes disagree with {MANIFEST}")
    rig = _load_bundled_rig(path, m, frames)
    _check_one_rate(path, m, graph, rig)
    return Character(path, m, codec, latents, roots, faces, graph, rig)


def _same_rate(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-9 * max(abs(a), abs(b))


def _check_one_rate(path: Path, m: CharacterMeta, graph: MotionGraph, rig: Rig | None) -> None:
    """A bundle has one capture rate, character.json's `fps`: the copies written beside it
    (`graph.fps` in character.json, graph/graph.json's, rig/rig.json's) must all be it, or
    the Player, the page and an export would each play a different clock."""
    fps = m.fps
    copies = [(f"{MANIFEST} graph.fps", (m.get("graph") or {}).get("fps")),
              (f"graph/{GRAPH.manifest}", graph.fps)]
    if rig is not None:
        copies.append((f"rig/{RIG_MANIFEST}", rig.meta.get("fps")))
    for where, other in copies:
        if other is None:  # an older bundle may not carry that copy
            continue
        if (isinstance(other, bool) or not isinstance(other, int | float)
                or not _same_rate(float(other), fps)):
            raise FormatError(f"{path / MANIFEST}: fps {fps:g} disagrees with {where} "
                              f"({other!r:.40}): a bundle has one capture rate")


def _load_bundled_rig(path: Path, m: CharacterMeta, frames: dict[str, int]) -> Rig | None:
    """The bundle's `rig/` (None for a bundle without one): loaded and checked like any rig
    (its files were verified with the bundle's), and required to be the bundle's: topology,
    vertices, motions and frame counts."""
    if f"rig/{RIG_MANIFEST}" not in m.files:
        if any(rel.startswith("rig/") for rel in m.files):
            raise FormatError(f"{path / MANIFEST}: lists rig files but no rig/{RIG_MANIFEST}")
        return None
    rig_dir = contained(path, "rig")
    rig = load_rig(rig_dir)
    theirs = {n: p.num_frames for n, p in rig.motions.items()}
    if (rig.meta.get("topology_hash") != m.topology_hash
            or rig.num_vertices != m.num_vertices or theirs != frames
            or list(theirs) != list(frames)):
        raise FormatError(f"{rig_dir}: the rig's topology, vertices or motions disagree with "
                          f"{MANIFEST}")
    return rig


def describe(path: str | Path) -> JsonObject:
    """`dynsurf info CHARACTER`: motions and the size broken down. The bundle is opened by
    `load_character`, the one check that `render`, `play`, `web` and `export` rely on
    (containment, sizes, SHA-256 of every file, then the codec, arrays and graph against the
    manifest; a bundle is a few MB), so `info` never calls "verified" a bundle they refuse."""
    path = Path(path)
    m = load_character(path).meta
    s = m.sizes
    return {
        "kind": "character",
        "path": str(path),
        "format_version": m.version,
        "written_by": m.get("written_by"),
        "codec": m.codec_name,
        "latent_dim": m.latent_dim,
        "vertices": m.num_vertices,
        "faces": m.get("num_faces"),
        "topology_hash": m.topology_hash,
        "fps": m.fps,
        "up_axis": m.up_axis,
        "units": m.units,
        "frames": m.total_frames,
        "motions": [{"name": x.name, "frames": x.frames, "seconds": round(x.frames / m.fps, 3)}
                    for x in m.motions],
        "sizes": {
            "decoder_bytes": s.get("decoder_bytes"),
            "latent_bytes": s.get("latent_bytes"),
            "graph_bytes": s.get("graph_bytes"),
            "faces_bytes": s.get("faces_bytes"),
            "root_bytes": s.get("root_bytes"),
            "total_bytes": s.get("total_bytes"),
            "decoder_parameter_bytes": s.get("decoder_parameter_bytes"),
            "encoder_bytes": s.get("encoder_bytes"),
            "encoder_bytes_not_shipped": s.get("encoder_bytes_not_shipped"),
            "rig_bytes": s.get("rig_bytes"),
        },
        "rig": m.get("rig"),
        "size_on_disk_bytes": _dir_bytes(path),
        "verified": "every payload file's size and SHA-256; the codec, latents, roots, faces "
                    "and graph load and agree with character.json",
    }
