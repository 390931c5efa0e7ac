"""The character's assets for the web player: `SITE/character/character.json` + `character.bin`.

The page plays the character from what the bundle itself ships, in compact binary form, and
rebuilds the decoder from `decoder_structure(codec)` (never the codec's files):

    character.json   format "dynsurf.web-character" v3: motions (name, frames, first node,
                     colour as in `dynsurf play`), fps, up axis, units, sizes, the bounding-box
                     diagonal, the decoder kind and sizes, the Player's per-motion figures, the
                     UI rules (`ui`, below: follow camera, circles, path motion, readout period
                     and the output rates the page takes, `ui.fps` {min, max, default}, the
                     CLI's `--fps` range `values.OUTPUT_FPS`), and for every array in
                     character.bin its dtype, shape, byte offset and length
    character.bin    little-endian arrays, each 8-byte aligned:
                     latents (total, d) float32 (the bundle's latents, bit for bit)
                     roots (total, 3) float32 (the bundle's root trajectories)
                     faces (F, 3) uint16 (uint32 from 65,536 vertices)
                     skin:   rest (N, 3) float32, index (N, J) uint8/uint16,
                             weight (N, J) uint8 (weight * 255, exact), x0 (K, 3, 4) float32,
                             basis (d, K, 3, 4) float16 (as the codec stores it),
                             the blend pivots (codec/bone_blend.py `Pivots`): pivot_centre
                             (K, 3) float64, pivot_shape (K, 3, 3) float64, pivot_parent
                             (K,) uint32 (K = a root) and
                             pivot_order (K,) uint32 (parents before children)
                     linear: mean (N, 3) float32, basis (d, N, 3) float16 when the codec's basis
                             is exactly float16 (PCA's default), else float32
                     graph:  edge_src/edge_dst (E,), edge_kind (E,) uint8 (0 step, 1 loop,
                             2 transition), edge_cost (E,) float32, edge_bv (E,), edge_cl (E,),
                             edge_yaw (E,) float64 (the Player's heading offset of the edge),
                             warp_u/warp_v (sum c_l,), default_next (nodes,),
                             next_edge (nodes, motions) (the next-hop table; all-ones = none)
                     families: family_phase (P,) float64 (graph/families.py: every member's
                             phase map, family by family, member by member; only with families)

`families` in character.json (absent or [] for a graph without them): per family its name,
reference and members (motion, loop cycle [start, end), speed units/s, turn deg/s), as
graph.json stores them, plus `rest_motion`: the motion the Python Player's `stop()` ends in
(docs/steering.md "Stop"; null if none), computed here because it needs decoded frames.

`ui` in character.json: the page's UI rules (follow camera, walk in circles, path motion,
readout period, output fps range), `synth/ui_rules.ui_rules_json()`: the constants `dynsurf
play`'s viewer uses, so the page copies none of them (it refuses a file without them).

Every array's dtype is the narrowest that holds it exactly (checked, not assumed). The JS reader
is `web/js/character.js` (`loadCharacter`)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dynsurf.atomic import atomic_write_bytes, atomic_write_json
from dynsurf.codec.base import decode_chunks
from dynsurf.codec.bone_blend import bone_pivots
from dynsurf.codec.structure import LinearStructure, SkinStructure, decoder_structure
from dynsurf.deploy.gltf_container import index_dtype
from dynsurf.errors import FormatError
from dynsurf.graph.families import families_to_json
from dynsurf.synth.ui_rules import ui_rules_json

if TYPE_CHECKING:
    from dynsurf.bundle import Character

WEB_FORMAT = "dynsurf.web-character"
WEB_VERSION = 3  # 2: the skin ships its blend pivots (rotation-aware blends); 3: `ui` rules
MANIFEST = "character.json"
PAYLOAD = "character.bin"
_ALIGN = 8


def _hex(rgb: np.ndarray) -> str:
    r, g, b = (int(round(255.0 * float(c))) for c in rgb)
    return f"#{r:02x}{g:02x}{b:02x}"


def _uint_dtype(max_value: int) -> np.dtype:
    for dt in (np.uint8, np.uint16, np.uint32):
        if max_value <= np.iinfo(dt).max:
            return np.dtype(dt)
    raise FormatError(f"value {max_value} does not fit 32 bits")


def _exact_float16(a: np.ndarray) -> bool:
    with np.errstate(over="ignore"):
        return bool(np.array_equal(a.astype(np.float16).astype(a.dtype), a))


@dataclass
class _Packer:
    """Arrays laid end to end (8-byte aligned) with their table of contents."""

    chunks: list[bytes]
    table: dict[str, dict[str, object]]
    size: int = 0

    def add(self, name: str, array: np.ndarray, dtype: np.dtype | type) -> None:
        a = np.ascontiguousarray(array)
        out = a.astype(np.dtype(dtype).newbyteorder("<"), copy=False)
        if out.dtype.kind in "ui" and not np.array_equal(out.astype(np.int64), a.astype(np.int64)):
            raise FormatError(f"web asset {name!r} does not fit {np.dtype(dtype).name}")
        pad = -self.size % _ALIGN
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        data = out.tobytes()
        self.table[name] = {"dtype": np.dtype(dtype).name, "shape": list(a.shape),
                            "offset": self.size, "bytes": len(data)}
        self.chunks.append(data)
        self.size += len(data)


def _diagonal(character: Character) -> float:
    """Bounding-box diagonal of every decoded (centred) frame of the character."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    z = character.all_latents()
    for block in decode_chunks(character.codec, z, 256):
        v = block.astype(np.float64).reshape(-1, 3)
        lo, hi = np.minimum(lo, v.min(axis=0)), np.maximum(hi, v.max(axis=0))
    return float(np.linalg.norm(hi - lo))


def _player_figures(character: Character) -> tuple[dict[str, dict[str, float | None]], float,
                                                   np.ndarray, str | None]:
    """Per-motion travel heading and path length, the character size and each edge's heading
    offset and the rest motion of `stop()`, exactly as the Python Player computes them (they
    feed discrete decisions: which motions travel, when a path is done, whether a transition
    turns the character, where stopping ends)."""
    from dynsurf.synth.player import Player

    player = Player(character)
    figures = {m: dict(zip(("heading", "travel"), player.travel(m), strict=True))
               for m in character.motions}
    g = character.graph
    yaw = np.zeros(len(g.edges), np.float64)
    for e in np.nonzero(g.edges.kind != 0)[0]:
        yaw[e] = player.heading_offset(g.edge(int(e)))
    rest = player.rest_motion() if player.families else None
    return figures, float(player.size), yaw, rest


def _add_families(pack: _Packer, character: Character, rest: str | None) -> dict[str, object]:
    """The graph's motion families: records in the manifest, phase maps in the payload."""
    families = list(getattr(character.graph, "families", None) or [])
    docs, phase = families_to_json(families)
    if families:
        pack.add("family_phase", phase, np.float64)
    return {"families": docs, "rest_motion": rest}


def _add_decoder(pack: _Packer, structure: SkinStructure | LinearStructure) -> dict[str, object]:
    if isinstance(structure, SkinStructure):
        w255 = np.rint(structure.weight.astype(np.float64) * 255.0)
        if not np.array_equal((w255 / 255.0).astype(np.float32), structure.weight):
            raise FormatError("skin weights are not multiples of 1/255; cannot ship them as bytes")
        K = structure.num_bones
        pack.add("rest", structure.rest, np.float32)
        pack.add("index", structure.index, _uint_dtype(max(K - 1, 0)))
        pack.add("weight", w255, np.uint8)
        pack.add("x0", structure.x0, np.float32)
        basis_dtype = np.float16 if _exact_float16(structure.basis) else np.float32
        pack.add("basis", structure.basis, basis_dtype)
        piv = structure.pivots
        if piv is None:
            piv = bone_pivots(structure.rest, structure.index, structure.weight, K)
        pack.add("pivot_centre", piv.centre, np.float64)
        pack.add("pivot_shape", piv.shape, np.float64)
        pack.add("pivot_parent", np.where(piv.parent < 0, K, piv.parent), np.uint32)
        pack.add("pivot_order", piv.order, np.uint32)
        return {"kind": "skin", "num_bones": K, "influences": int(structure.index.shape[1]),
                "latent_dim": structure.latent_dim}
    pack.add("mean", structure.mean, np.float32)
    basis_dtype = np.float16 if _exact_float16(structure.basis) else np.float32
    pack.add("basis", structure.basis, basis_dtype)
    return {"kind": "linear", "latent_dim": structure.latent_dim}


def _add_graph(pack: _Packer, character: Character, yaw: np.ndarray) -> dict[str, object]:
    g = character.graph
    E = g.edges
    nodes = int(g.num_nodes)
    node_t = _uint_dtype(max(nodes - 1, 0))
    pack.add("edge_src", E.src, node_t)
    pack.add("edge_dst", E.dst, node_t)
    pack.add("edge_kind", E.kind, np.uint8)
    pack.add("edge_cost", E.cost, np.float32)
    pack.add("edge_bv", E.b_v, _uint_dtype(int(E.b_v.max(initial=0))))
    pack.add("edge_cl", E.c_l, _uint_dtype(int(E.c_l.max(initial=0))))
    pack.add("edge_yaw", yaw, np.float64)
    warp_t = _uint_dtype(int(max(E.warp_u.max(initial=0), E.warp_v.max(initial=0))))
    if int(min(E.warp_u.min(initial=0), E.warp_v.min(initial=0))) < 0:
        raise FormatError("graph warps hold negative offsets")
    pack.add("warp_u", E.warp_u, warp_t)
    pack.add("warp_v", E.warp_v, warp_t)
    # edge numbers; -1 (no route) becomes the dtype's all-ones value
    edge_t = _uint_dtype(len(E))  # len(E) itself must fit: it is never an edge number
    none = int(np.iinfo(edge_t).max)
    table = np.where(g.next_edge_table < 0, none, g.next_edge_table)
    pack.add("default_next", g.default_next, edge_t)
    pack.add("next_edge", table, edge_t)
    return {"nodes": nodes, "edges": len(E), "warp_length": int(len(E.warp_u)),
            "no_edge": none}


def write_web_character(character: Character, directory: str | Path) -> dict[str, int]:
    """Write `directory/character.json` and `directory/character.bin` for the web player.

    Raises `NotExportableError` (from `decoder_structure`) for a codec the page cannot decode.
    Returns the bytes written per file."""
    from dynsurf.palette import motion_colour

    structure = decoder_structure(character.codec)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    pack = _Packer([], {})
    motions = list(character.motions)
    pack.add("latents", character.all_latents(), np.float32)
    pack.add("roots", character.all_roots(), np.float32)
    faces = np.asarray(character.faces, np.int64)
    pack.add("faces", faces, index_dtype(character.num_vertices))
    decoder = _add_decoder(pack, structure)
    figures, size, yaw, rest = _player_figures(character)
    graph = _add_graph(pack, character, yaw)
    families = _add_families(pack, character, rest)
    payload = b"".join(pack.chunks)
    offsets = character.frame_offsets()
    manifest = {
        "format": WEB_FORMAT,
        "version": WEB_VERSION,
        "name": character.meta.name,
        "motions": [{"name": m, "frames": character.frames(m), "offset": int(offsets[m]),
                     "color": _hex(motion_colour(i)), **figures[m]}
                    for i, m in enumerate(motions)],
        "fps": character.fps,
        "up_axis": character.up_axis,
        "units": character.units,
        "num_vertices": character.num_vertices,
        "num_faces": int(len(faces)),
        "latent_dim": int(structure.latent_dim),
        "diagonal": _diagonal(character),
        "size": size,
        "decoder": decoder,
        "graph": graph,
        **families,
        "ui": ui_rules_json(),
        "payload": {"file": PAYLOAD, "bytes": len(payload),
                    "sha256": hashlib.sha256(payload).hexdigest()},
        "arrays": pack.table,
        "bundle_bytes": int(character.meta.sizes.get("total_bytes") or 0),
    }
    atomic_write_bytes(directory / PAYLOAD, payload)
    atomic_write_json(directory / MANIFEST, manifest)
    return {PAYLOAD: len(payload), MANIFEST: len(json.dumps(manifest, indent=2)) + 1}
