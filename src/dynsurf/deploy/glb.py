"""`dynsurf export CHARACTER -o character.glb`: a Character bundle as one glTF 2.0 file.

Scene (docs/formats.md, "glTF export"; `<name>` is the bundle's name without `.character`):

    <name> rig     static: rotation data up axis -> +Y, uniform scale units -> metres
                   ("<name> axes" for morph targets; Blender names the armature after it)
      <name> root  animated translation = the root trajectory (data units)
        skin:  bone_k (T = t_k, R = U_k, S = S_k) -> joint_k (R = V_k^T), k = 0..K-1
        morph: the mesh itself (animated morph weights; this node is named `<name>`)
    <name>         (skin only) the skinned mesh, at the scene root without a transform, as
                   glTF requires; its joints are joint_0..joint_{K-1}, no inverse bind matrices

The mesh has one PBR material, `<name> surface` (`material`): a neutral skin-like colour.
One animation per motion, named after it, one LINEAR keyframe per captured frame at the
capture rate. The whole character (latents, roots, decoder parameters, motion graph with every
edge, warp and the next-hop tables) travels in the root extension `DYNSURF_motion_graph`.

Representations (`representation=`):
- "skin" (default codec): the codec *is* linear blend skinning; each affine bone becomes a
  2-node TRS chain (`dynsurf.deploy.gltf_trs`), exact at every keyframe up to float32.
- "morph" (PCA, and the default codec expanded): decode is linear in z, so the targets are the
  basis, each scaled by max|z_j| so that the weights stay in [-1, 1]; `targets="int16"|"int8"`
  stores them quantised (KHR_mesh_quantization), which is smaller but not exact."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dynsurf.atomic import prepare_output
from dynsurf.bundle import Character
from dynsurf.codec.structure import LinearStructure, SkinStructure, decoder_structure
from dynsurf.data.axes import to_y_up
from dynsurf.data.formats.base import UNITS_PER_METRE
from dynsurf.deploy import check_outside_bundle
from dynsurf.deploy.gltf_container import (
    ARRAY_BUFFER,
    ELEMENT_ARRAY_BUFFER,
    GLTF_FILE,
    GltfBuilder,
    index_dtype,
)
from dynsurf.deploy.gltf_trs import decompose_clip
from dynsurf.errors import InputError
from dynsurf.palette import motion_colour

EXTENSION = "DYNSURF_motion_graph"
EXTENSION_VERSION = 1
Representation = Literal["auto", "skin", "morph"]
TargetType = Literal["float32", "int16", "int8"]
GLTF_FORMATS = ("glb", "gltf")


@dataclass
class GltfExport:
    """What `export_gltf` wrote."""

    paths: list[Path]
    representation: str
    targets: str
    bytes: int
    animations: list[str]
    extensions_required: list[str] = field(default_factory=list)


def gltf_format(output: Path, fmt: str | None) -> str:
    """The container to write: `fmt` when given, else from the suffix (.glb / .gltf)."""
    if fmt is None:
        fmt = output.suffix.lower().lstrip(".")
    if fmt not in GLTF_FORMATS:
        raise InputError(
            f"a character exports to glTF only: name the file .glb or .gltf "
            f"(or pass --format glb|gltf), got {fmt or 'no suffix'!r}", path=output)
    return fmt


def gltf_axes(character: Character) -> tuple[np.ndarray, float]:
    """(3, 3) rotation data -> glTF (+Y up) and the metres per data unit (1 when unknown)."""
    return to_y_up(character.up_axis), float(UNITS_PER_METRE.get(character.units, 1.0))


def _quat_of(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return [float(x) for x in Rotation.from_matrix(R).as_quat()]


def vertex_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals `(N, 3)` float32 of `positions` (N, 3) with `faces`
    (F, 3); a vertex on no face gets +Y."""
    p = positions.astype(np.float64)
    fn = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    n = np.zeros_like(p)
    for c in range(3):
        np.add.at(n, faces[:, c], fn)
    length = np.linalg.norm(n, axis=1)
    bad = length < 1e-20
    n[bad] = (0.0, 1.0, 0.0)
    length[bad] = 1.0
    return (n / length[:, None]).astype(np.float32)


def character_title(name: str) -> str:
    """The name an artist reads on the file's objects: a bundle's folder name without its
    `.character` suffix (`samba.character` -> `samba`)."""
    stem = name[:-len(".character")] if name.endswith(".character") else name
    return stem.strip() or "character"


def material(name: str) -> dict[str, Any]:
    """The PBR material every export gives the mesh: a neutral skin-like base colour, not
    metallic, roughness 0.6, so engines show the surface plainly shaded rather than in
    their default white or grey."""
    return {"name": name, "pbrMetallicRoughness": {
        "baseColorFactor": [0.80, 0.62, 0.52, 1.0], "metallicFactor": 0.0,
        "roughnessFactor": 0.6}}


def _skin_attributes(s: SkinStructure) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """JOINTS_n (uint8/uint16) and WEIGHTS_n (normalised uint8, exact: weights are k/255)
    sets of four; duplicate bones of a vertex merged, unused slots joint 0 weight 0."""
    idx = np.asarray(s.index, np.int64).copy()
    w = np.rint(np.asarray(s.weight, np.float64) * 255.0).astype(np.int64)
    J = idx.shape[1]
    for a in range(J):
        for b in range(a + 1, J):
            dup = (idx[:, a] == idx[:, b]) & (w[:, b] > 0)
            w[dup, a] += w[dup, b]
            w[dup, b] = 0
    idx[w == 0] = 0
    if not np.all(w.sum(axis=1) == 255):
        raise InputError("codec skin weights are not multiples of 1/255 summing to one")
    sets = -(-J // 4)
    pad = sets * 4 - J
    idx = np.pad(idx, ((0, 0), (0, pad)))
    w = np.pad(w, ((0, 0), (0, pad)))
    jtype = np.uint8 if s.num_bones <= 256 else np.uint16
    joints = [idx[:, 4 * i:4 * i + 4].astype(jtype) for i in range(sets)]
    weights = [w[:, 4 * i:4 * i + 4].astype(np.uint8) for i in range(sets)]
    return joints, weights


def _quantise(targets: np.ndarray, kind: TargetType) -> tuple[np.ndarray, float]:
    """(d, N, 3) float -> normalised ints and the one scale M with value = M * int / max_int."""
    info = np.iinfo(np.int16 if kind == "int16" else np.int8)
    M = float(np.abs(targets).max()) or 1.0
    q = np.clip(np.rint(targets / M * info.max), -info.max, info.max)
    return q.astype(info.dtype), M


def _graph_arrays(character: Character) -> dict[str, np.ndarray]:
    g = character.graph
    E = g.edges
    out: dict[str, np.ndarray] = {
        "edge_src": E.src.astype(np.int32), "edge_dst": E.dst.astype(np.int32),
        "edge_kind": E.kind.astype(np.int8), "edge_cost": E.cost.astype(np.float64),
        "edge_c_d": E.c_d.astype(np.float64), "edge_c_l": E.c_l.astype(np.int32),
        "edge_b_u": E.b_u.astype(np.int32), "edge_b_v": E.b_v.astype(np.int32),
        "edge_warp_offsets": E.warp_offsets.astype(np.int32),
        "edge_warp_u": E.warp_u.astype(np.int32), "edge_warp_v": E.warp_v.astype(np.int32),
        "default_next": g.default_next.astype(np.int32),
        "next_edge": g.next_edge_table.astype(np.int32),
        "dist_to_motion": g.dist_to_motion.astype(np.float64),
    }
    return out


def _extension(b: GltfBuilder, character: Character, arrays: dict[str, np.ndarray],
               extra: dict[str, Any]) -> dict[str, Any]:
    from dynsurf.graph.graph_file import jsonable

    # all arrays in one buffer view (one "unused object" info from the validator, not one
    # per array), each 8-byte aligned inside it
    described, blobs, offset = {}, [], 0
    for name, a in arrays.items():
        data = np.ascontiguousarray(a).astype(a.dtype.newbyteorder("<")).tobytes()
        described[name] = {"byteOffset": offset, "dtype": a.dtype.name, "shape": list(a.shape)}
        pad = (-len(data)) % 8
        blobs.append(data + b"\0" * pad)
        offset += len(data) + pad
    view = b.buffer_view(b"".join(blobs))
    offsets = character.frame_offsets()
    return {
        "version": EXTENSION_VERSION,
        "fps": character.fps,
        "up_axis": character.up_axis,
        "units": character.units,
        "num_vertices": character.num_vertices,
        "latent_dim": character.latent_dim,
        "codec": character.meta.codec_name,
        "motions": [
            {"name": m, "frames": character.frames(m), "offset": offsets[m], "animation": i,
             "color": "#" + "".join(f"{int(round(255 * c)):02x}" for c in motion_colour(i))}
            for i, m in enumerate(character.motions)
        ],
        "edge_kinds": ["step", "loop", "transition"],
        "graph_meta": jsonable(character.graph.meta),
        "bufferView": view,
        "arrays": described,
        **extra,
    }


#: what `overwrite` may replace: a regular file (never a folder or a link)
GLTF_KIND = GLTF_FILE


def export_gltf(
    character: Character, output: str | Path, *, fmt: str | None = None,
    representation: Representation = "auto", targets: TargetType = "float32",
    overwrite: bool = False,
) -> GltfExport:
    """Write `character` as .glb (or .gltf + .bin); returns what was written."""
    output = Path(output)
    fmt = gltf_format(output, fmt)
    if output.is_dir():
        raise InputError(f"is a directory; give a file name ending .{fmt}", path=output)
    # a .gltf's buffer goes beside it under a name derived from its bytes (write_gltf)
    check_outside_bundle(output, character.path)
    # refused before any work: an existing file without overwrite, else anything but a
    # regular file (checked again when writing: another export may finish first)
    prepare_output(output, overwrite=overwrite, kind=GLTF_KIND)
    structure = decoder_structure(character.codec)  # NotExportableError for paper/ae
    if representation == "auto":
        representation = "skin" if isinstance(structure, SkinStructure) else "morph"
    if representation == "skin" and not isinstance(structure, SkinStructure):
        raise InputError(f"codec {character.meta.codec_name!r} is not a skin: export it "
                         "with morph targets (representation 'morph')")
    if targets != "float32" and representation != "morph":
        raise InputError(f"quantised targets ({targets}) apply to morph targets only")

    C, metres = gltf_axes(character)
    title = character_title(character.meta.name)
    b = GltfBuilder()
    doc = b.doc
    doc["asset"]["generator"] = "dynsurf"
    # names an artist reads: Blender calls the armature after node 0 and each action
    # "<animation>_<armature>" ("walk_samba rig"); the mesh object after the mesh's node
    skin_rep = representation == "skin"
    nodes: list[dict[str, Any]] = [
        {"name": f"{title} rig" if skin_rep else f"{title} axes", "rotation": _quat_of(C),
         "scale": [metres] * 3, "children": [1]},
        {"name": f"{title} root" if skin_rep else title},
    ]
    doc["materials"] = [material(f"{title} surface")]
    faces = np.asarray(character.faces, np.int64)
    indices = b.accessor(faces.reshape(-1).astype(index_dtype(character.num_vertices)),
                         target=ELEMENT_ARRAY_BUFFER)
    motions = character.motions
    times = {m: (np.arange(character.frames(m)) / character.fps).astype(np.float32)
             for m in motions}
    arrays: dict[str, np.ndarray] = {
        "latents": character.all_latents().astype(np.float32),
        "roots": character.all_roots().astype(np.float32),
    }
    channels: dict[str, list[tuple[int, str, np.ndarray]]] = {m: [] for m in motions}
    for m in motions:
        channels[m].append((1, "translation", character.roots[m].astype(np.float32)))
    extensions_required: list[str] = []
    extra: dict[str, Any] = {"representation": representation, "axis_node": 0, "root_node": 1}

    if representation == "skin":
        assert isinstance(structure, SkinStructure)
        K = structure.num_bones
        rest = np.asarray(structure.rest, np.float32)
        attrs = {
            "POSITION": b.accessor(rest, target=ARRAY_BUFFER, minmax=True),
            "NORMAL": b.accessor(vertex_normals(rest, faces), target=ARRAY_BUFFER),
        }
        joints, weights = _skin_attributes(structure)
        for i, (jn, wn) in enumerate(zip(joints, weights, strict=True)):
            attrs[f"JOINTS_{i}"] = b.accessor(jn, target=ARRAY_BUFFER)
            attrs[f"WEIGHTS_{i}"] = b.accessor(wn, target=ARRAY_BUFFER, normalized=True)
        bone0, joint0 = len(nodes), len(nodes) + K
        nodes[1]["children"] = list(range(bone0, bone0 + K))
        for k in range(K):
            nodes.append({"name": f"bone_{k}", "children": [joint0 + k]})
        for k in range(K):
            nodes.append({"name": f"joint_{k}"})
        mesh_node = len(nodes)
        nodes.append({"name": title, "mesh": 0, "skin": 0})
        doc["skins"] = [{"name": f"{title} rig", "skeleton": 0,
                         "joints": list(range(joint0, joint0 + K))}]
        doc["meshes"] = [{"name": title, "primitives": [
            {"attributes": attrs, "indices": indices, "mode": 4, "material": 0}]}]
        scene_nodes = [0, mesh_node]
        x0 = np.asarray(structure.x0, np.float64)
        for m in motions:
            trs = decompose_clip(structure.bones(character.latents[m]), x0)
            for k in range(K):
                channels[m] += [
                    (bone0 + k, "translation", trs.parent_t[:, k]),
                    (bone0 + k, "rotation", trs.parent_q[:, k]),
                    (bone0 + k, "scale", trs.parent_s[:, k]),
                    (joint0 + k, "rotation", trs.child_q[:, k]),
                ]
        arrays["bones_x0"] = np.asarray(structure.x0, np.float32)
        arrays["bones_basis"] = np.asarray(structure.basis, np.float16)
        if not np.array_equal(arrays["bones_basis"].astype(np.float32), structure.basis):
            arrays["bones_basis"] = np.asarray(structure.basis, np.float32)
        extra["bone_nodes"] = [bone0, joint0, K]
        extra["mesh_node"] = mesh_node
    else:
        if isinstance(structure, SkinStructure):  # expand: decode(z) = skin(x0) + sum z_j skin(B_j)
            mean = structure.skin(structure.x0)
            basis = structure.skin(structure.basis)
        else:
            assert isinstance(structure, LinearStructure)
            mean = np.asarray(structure.mean, np.float64)
            basis = np.asarray(structure.basis, np.float64)
        z = character.all_latents().astype(np.float64)
        scale = np.abs(z).max(axis=0)
        scale[scale == 0] = 1.0
        tgt = basis * scale[:, None, None]
        node_scale = 1.0
        if targets == "float32":
            position = mean.astype(np.float32)
            target_arrays = [t.astype(np.float32) for t in tgt]
            normalized = False
        else:
            q, node_scale = _quantise(tgt, targets)
            position = (mean / node_scale).astype(np.float32)
            target_arrays = list(q)
            normalized = True
            extensions_required.append("KHR_mesh_quantization")
        attrs = {"POSITION": b.accessor(position, target=ARRAY_BUFFER, minmax=True)}
        tacc = [{"POSITION": b.accessor(t, target=ARRAY_BUFFER, minmax=True,
                                        normalized=normalized)} for t in target_arrays]
        d = len(tgt)
        doc["meshes"] = [{"name": title, "weights": [0.0] * d, "primitives": [
            {"attributes": attrs, "indices": indices, "mode": 4, "material": 0,
             "targets": tacc}]}]
        nodes[1]["mesh"] = 0
        if node_scale != 1.0:
            nodes[1]["scale"] = [node_scale] * 3
        scene_nodes = [0]
        for m in motions:
            w = (character.latents[m].astype(np.float64) / scale).astype(np.float32)
            channels[m].append((1, "weights", w.reshape(-1)))
        arrays["weight_scale"] = scale.astype(np.float32)
        extra["mesh_node"] = 1
        extra["targets"] = targets
        if targets != "float32":
            extra["target_dequantisation_scale"] = node_scale

    doc["nodes"] = nodes
    doc["scenes"] = [{"name": title, "nodes": scene_nodes}]
    doc["scene"] = 0
    anims = []
    for m in motions:
        t_acc = b.accessor(times[m], minmax=True)
        outs = b.packed_accessors([a.reshape(len(a), -1) if a.ndim > 1 else a
                                   for _, _, a in channels[m]])
        samplers = [{"input": t_acc, "output": o, "interpolation": "LINEAR"} for o in outs]
        chans = [{"sampler": i, "target": {"node": node, "path": path}}
                 for i, (node, path, _) in enumerate(channels[m])]
        anims.append({"name": m, "samplers": samplers, "channels": chans})
    doc["animations"] = anims
    doc["extensions"] = {EXTENSION: _extension(b, character, {**arrays,
                                                               **_graph_arrays(character)}, extra)}
    doc["extensionsUsed"] = [EXTENSION, *extensions_required]
    if extensions_required:
        doc["extensionsRequired"] = extensions_required
    paths = (b.write_glb(output, overwrite=overwrite) if fmt == "glb"
             else b.write_gltf(output, overwrite=overwrite))
    return GltfExport(paths, representation, targets if representation == "morph" else "-",
                      sum(p.stat().st_size for p in paths), motions, extensions_required)
