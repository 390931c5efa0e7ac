"""The Graph directory (format "dynsurf.graph", version 1)::

    GRAPH/
      graph.json   format, version, motions + frame counts + offsets, fps, alpha, blend bounds,
                   the model or dataset it was built from (topology + content hash), build
                   statistics (edges before / after pruning, clips, reachability, timings)
      graph.npz    edge arrays (edge_src, edge_dst, edge_kind, edge_cost, edge_c_d, edge_c_l,
                   edge_b_u, edge_b_v, edge_warp_offsets, edge_warp_u, edge_warp_v),
                   default_next (N,), next_edge (N, M), dist_to_motion (N, M), and, when the
                   graph has motion families (graph.json `families`), family_phase (P,)

Written atomically (the directory appears only when complete); loading needs nothing else.

This module is the format itself, in terms of the plain `GraphFile` record; the
`MotionGraph`-level calls (`save_graph`, `load_graph`, `describe`) are in graph/store.py, and
`MotionGraph.load` reads through `read_graph_file` here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, NotRequired, TypedDict

import numpy as np

from dynsurf.artifacts import GRAPH
from dynsurf.atomic import atomic_dir, atomic_write_json, prepare_output, replaceable
from dynsurf.errors import FormatError
from dynsurf.graph.edges import EDGE_FIELDS, KINDS, STEP, EdgeArrays
from dynsurf.graph.families import Family, families_from_json, families_to_json
from dynsurf.manifest import (
    FPS,
    Anything,
    Bool,
    DictOf,
    Int,
    JsonObject,
    ListOf,
    Manifest,
    MotionEntry,
    Name,
    Nullable,
    Num,
    Obj,
    Str,
    check_offsets,
    contained,
    load_npz,
    motion_entries,
    save_npz,
)
from dynsurf.manifest import read_manifest as _read_manifest

GRAPH_VERSION = GRAPH.version
#: what `overwrite` may replace: only another graph (or an empty directory)
KIND = replaceable(GRAPH)

_MAYBE_NUM = Nullable(Num())


class ClipRecord(TypedDict, total=False):
    """One entry of graph.json `clips` (SCHEMA checks it): a motion's loop, if it has one."""

    motion: str
    cyclic: bool | None
    #: [start, end) frames of its loop cycle
    loop: list[int] | None


class ReachabilityProblem(TypedDict):
    """One entry of graph.json `reachability.problems` (SCHEMA checks it)."""

    motion: str
    why: str
    stranded: NotRequired[bool]
    unreachable_from: NotRequired[list[str]]

#: every graph.json field the code reads, checked on open (dynsurf.manifest)
SCHEMA = Obj(
    required={
        "fps": FPS,
        "motions": ListOf(Obj(required={"name": Name, "frames": Int(lo=1), "offset": Int()}),
                          lo=1, unique="name"),
    },
    optional={
        "num_nodes": Int(),
        "num_edges": Int(),
        "alpha": _MAYBE_NUM,
        "blend_min_s": _MAYBE_NUM,
        "blend_max_s": _MAYBE_NUM,
        "source": Obj(optional={"kind": Str(), "path": Nullable(Str()), "name": Nullable(Str()),
                                "topology_hash": Nullable(Str()),
                                "content_hash": Nullable(Str())}),
        "clips": ListOf(Obj(optional={"motion": Str(), "cyclic": Nullable(Bool),
                                      "loop": Nullable(ListOf(Int(), lo=2, hi=2))})),
        "reachability": Obj(optional={"problems": ListOf(Obj(
            required={"motion": Str(), "why": Str()},
            optional={"stranded": Bool, "unreachable_from": ListOf(Str())}))}),
        "edges_before": DictOf(Anything),
        # motion families (graph/families.py); their phases are graph.npz `family_phase`
        "families": ListOf(Obj(
            required={"name": Name, "reference": Name, "members": ListOf(Obj(required={
                "motion": Name, "cycle": ListOf(Int(), lo=2, hi=2), "speed": Num(lo=0),
                "turn": Num()}), lo=2, unique="motion")},
            optional={"declared": Bool, "match_cost": Num(lo=0)}), unique="name"),
    },
)


@dataclass(frozen=True, eq=False)
class GraphMeta(Manifest):
    """graph.json after its check (`read_manifest`), typed. `fps` is the capture rate of the
    model or dataset it was built from."""

    fps: float
    motions: tuple[MotionEntry, ...]
    num_nodes: int
    #: as recorded (None: not recorded; the arrays then give it)
    num_edges: int | None
    #: what it was built from: kind, path, name, topology_hash, content_hash ({}: unknown)
    source: Mapping[str, Any]

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> GraphMeta:
        """From a graph.json whose every field the schema checked."""
        motions = motion_entries(d["motions"])
        return cls(raw=MappingProxyType(dict(d)), fps=float(d["fps"]), motions=motions,
                   num_nodes=int(d.get("num_nodes", sum(m.frames for m in motions))),
                   num_edges=d.get("num_edges"), source=d.get("source", {}))


@dataclass
class GraphFile:
    """What a graph directory holds, as arrays and plain data (N nodes, M motions, E edges)."""

    motions: list[str]  # (M,) names, in dataset order
    frames: list[int]  # (M,) frame counts; node numbering is their running sum
    fps: float
    edges: EdgeArrays  # (E,) edges
    default_next: np.ndarray  # (N,) int64 edge index of each node's default continuation
    next_edge: np.ndarray  # (N, M) int64 first edge of the cheapest route into each motion
    dist_to_motion: np.ndarray  # (N, M) float64 cost of that route (inf: unreachable)
    meta: JsonObject = field(default_factory=dict)  # the rest of graph.json: the build record
    families: list[Family] = field(default_factory=list)  # motion families (none: [])

    def offsets(self) -> list[int]:
        """First global node of each motion, `(M,)`."""
        return [int(o) for o in np.concatenate([[0], np.cumsum(self.frames)])[:-1]]


def write_graph_file(data: GraphFile, path: str | Path, *, overwrite: bool = False) -> Path:
    """Write `data` as the graph directory `path`, atomically."""
    path = Path(path)
    prepare_output(path, overwrite=overwrite, kind=KIND)
    doc = {
        "format": GRAPH.format,
        "version": GRAPH.version,
        "fps": data.fps,
        "num_nodes": int(sum(data.frames)),
        "num_edges": len(data.edges),
        "motions": [
            {"name": m, "frames": f, "offset": o}
            for m, f, o in zip(data.motions, data.frames, data.offsets(), strict=True)
        ],
        **{k: v for k, v in data.meta.items() if k not in ("fps", "families")},
    }
    arrays = {**data.edges.to_npz(), "default_next": data.default_next,
              "next_edge": data.next_edge, "dist_to_motion": data.dist_to_motion}
    if data.families:
        doc["families"], arrays["family_phase"] = families_to_json(data.families)
    with atomic_dir(path, overwrite=overwrite, kind=KIND) as tmp:
        save_npz(tmp / "graph.npz", arrays)
        atomic_write_json(tmp / "graph.json", jsonable(doc))
    return path


def jsonable(x: Any) -> Any:
    """`x` (JSON-like, possibly holding numpy scalars and arrays, e.g. `(E,)`) as plain JSON
    values: dict keys as str, arrays as lists."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if isinstance(x, Path):
        return str(x)
    return x


def read_manifest(path: str | Path) -> GraphMeta:
    """graph.json of the graph directory `path`, format, version and schema checked, and its
    motions' offsets (the running sum of frames), as the typed `GraphMeta`."""
    path = Path(path)
    doc = _read_manifest(path, GRAPH, schema=SCHEMA)
    check_offsets(doc["motions"], "motions", path / GRAPH.manifest)
    return GraphMeta.from_json(doc)


def read_graph_file(path: str | Path) -> GraphFile:
    """Open a graph directory: graph.json checked field by field, then every array of
    graph.npz checked against it (shapes, dtypes, index ranges), so a corrupt or hostile
    graph is a FormatError here, never a crash in the Player."""
    path = Path(path)
    doc = read_manifest(path)
    jpath = path / GRAPH.manifest
    motions = [m.name for m in doc.motions]
    frames = [m.frames for m in doc.motions]
    fps = doc.fps
    N, M = sum(frames), len(motions)
    if doc.num_nodes != N:
        raise FormatError(f"{jpath}: malformed graph.json: num_nodes {doc.num_nodes} is not "
                          f"the sum of the motions' frames ({N})")
    npz = contained(path, "graph.npz")
    z = load_npz(npz, [f"edge_{k}" for k in EDGE_FIELDS]
                 + ["default_next", "next_edge", "dist_to_motion"])
    edges = EdgeArrays.from_npz(z)
    default_next, nxt, dist = z["default_next"], z["next_edge"], z["dist_to_motion"]
    _check_arrays(npz, edges, default_next, nxt, dist, N, M, doc.num_edges)
    families: list[Family] = []
    if doc.get("families"):  # graphs written before families have none
        phase = load_npz(npz, ["family_phase"])["family_phase"]
        families = families_from_json(doc["families"], phase, dict(zip(motions, frames,
                                                                      strict=True)), str(jpath))
    meta = {k: v for k, v in doc.items()
            if k not in ("format", "version", "fps", "motions", "num_nodes", "num_edges",
                         "families")}
    return GraphFile(motions, frames, fps, edges, default_next, nxt, dist, meta, families)


def _check_arrays(npz: Path, edges: EdgeArrays, default_next: np.ndarray, nxt: np.ndarray,
                  dist: np.ndarray, N: int, M: int, num_edges: int | None) -> None:
    E = len(edges.src)

    def bad(what: str) -> FormatError:
        return FormatError(f"{npz}: {what} (graph.json: {N} nodes, {M} motions, "
                           f"{num_edges if num_edges is not None else E} edges)")

    ints = {k: getattr(edges, k) for k in ("src", "dst", "kind", "c_l", "b_u", "b_v",
                                            "warp_offsets", "warp_u", "warp_v")}
    ints.update(default_next=default_next, next_edge=nxt)
    for k, a in ints.items():
        if a.dtype.kind not in "iu":
            raise bad(f"{k} has dtype {a.dtype}, expected integers")
    for k in ("cost", "c_d"):
        if getattr(edges, k).dtype.kind not in "fiu":
            raise bad(f"edge_{k} has dtype {getattr(edges, k).dtype}, expected numbers")
    if dist.dtype.kind not in "fiu":
        raise bad(f"dist_to_motion has dtype {dist.dtype}, expected numbers")
    for k in ("src", "dst", "kind", "cost", "c_d", "c_l", "b_u", "b_v"):
        if getattr(edges, k).shape != (E,):
            raise bad(f"edge_{k} has shape {getattr(edges, k).shape}, expected ({E},)")
    if num_edges is not None and num_edges != E:
        raise bad(f"{E} edges in the arrays")
    if default_next.shape != (N,) or nxt.shape != (N, M) or dist.shape != (N, M):
        raise bad("tables do not match the node and motion counts")
    offs = edges.warp_offsets
    if (offs.shape != (E + 1,) or edges.warp_u.ndim != 1 or edges.warp_v.ndim != 1
            or len(edges.warp_u) != len(edges.warp_v) or int(offs[0]) != 0
            or int(offs[-1]) != len(edges.warp_u)
            or not np.array_equal(np.diff(offs.astype(np.int64)), edges.c_l.astype(np.int64))):
        raise bad("warp arrays do not match the edges' blend lengths")
    if not E:
        raise bad("no edges")
    if (edges.src.min() < 0 or edges.src.max() >= N or edges.dst.min() < 0
            or edges.dst.max() >= N or edges.kind.min() < 0 or edges.kind.max() >= len(KINDS)
            or edges.c_l.min() < 1 or edges.b_u.min() < 0 or edges.b_v.min() < 0):
        raise bad("edge indices out of range")
    if not (np.isfinite(edges.cost).all() and np.isfinite(edges.c_d).all()):
        raise bad("edge costs are not finite")
    rep_bu = np.repeat(edges.b_u.astype(np.int64), edges.c_l.astype(np.int64))
    rep_bv = np.repeat(edges.b_v.astype(np.int64), edges.c_l.astype(np.int64))
    blended = np.repeat(edges.kind != STEP, edges.c_l.astype(np.int64))
    wu, wv = edges.warp_u.astype(np.int64), edges.warp_v.astype(np.int64)
    if ((wu < 0) | (wv < 0) | (blended & ((wu >= rep_bu) | (wv >= rep_bv)))).any():
        raise bad("warp offsets outside their blend windows")
    blend = edges.kind != STEP
    src, dst = edges.src.astype(np.int64), edges.dst.astype(np.int64)
    if blend.any() and ((src[blend] + edges.b_u[blend] - 1 >= N).any()
                        or (dst[blend] - edges.b_v[blend] + 1 < 0).any()):
        raise bad("blend windows outside the graph's frames")
    if (default_next.min() < 0 or default_next.max() >= E or nxt.min() < -1 or nxt.max() >= E
            or not np.array_equal(src[default_next.astype(np.int64)], np.arange(N))):
        raise bad("next-edge tables point at missing edges")
    if np.isnan(dist).any():
        raise bad("dist_to_motion holds NaN")


