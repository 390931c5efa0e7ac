"""The Graph directory (format "dynsurf.graph", version 1)::

    GRAPH/
      graph.json   format, version, motions + frame counts + offsets, fps, alpha, blend bounds,
                   the model or dataset it was built from (topology + content hash), build
                   statistics (edges before / after pruning, clips, reachability, timings)
      graph.npz    edge arrays (edge_src, edge_dst, edge_kind, edge_cost, edge_c_d, edge_c_l,
                   edge_b_u, edge_b_v, edge_warp_offsets, edge_warp_u, edge_warp_v),
                   default_next (N,), next_edge (N, M), dist_to_motion (N, M)

Written atomically (the directory appears only when complete); loading needs nothing else.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dynsurf.atomic import atomic_dir, atomic_write_json
from dynsurf.errors import FormatError
from dynsurf.graph.motion_graph import KINDS, EdgeArrays, MotionGraph
from dynsurf.manifest import read_manifest as _read_manifest

GRAPH_FORMAT = "dynsurf.graph"
GRAPH_VERSION = 1


def save_graph(graph: MotionGraph, path: str | Path, *, overwrite: bool = False) -> Path:
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} already exists (use --overwrite)")
    doc = {
        "format": GRAPH_FORMAT,
        "version": GRAPH_VERSION,
        "fps": graph.fps,
        "num_nodes": graph.num_nodes,
        "num_edges": len(graph.edges),
        "motions": [
            {"name": m, "frames": f, "offset": graph.offsets[m]}
            for m, f in zip(graph.motions, graph.frames, strict=True)
        ],
        **{k: v for k, v in graph.meta.items() if k not in ("fps",)},
    }
    with atomic_dir(path, overwrite=overwrite) as tmp:
        with open(tmp / "graph.npz", "wb") as fh:
            np.savez(
                fh, **graph.edges.to_npz(), default_next=graph.default_next,
                next_edge=graph.next_edge_table, dist_to_motion=graph.dist_to_motion,
            )
        atomic_write_json(tmp / "graph.json", _jsonable(doc))
    return path


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if isinstance(x, Path):
        return str(x)
    return x


def read_manifest(path: str | Path) -> dict[str, Any]:
    return _read_manifest(
        path, "graph.json", fmt=GRAPH_FORMAT, version=GRAPH_VERSION, kind="graph",
        rebuild="dynsurf graph",
    )


def load_graph(path: str | Path) -> MotionGraph:
    path = Path(path)
    doc = read_manifest(path)
    try:
        motions = [m["name"] for m in doc["motions"]]
        frames = [int(m["frames"]) for m in doc["motions"]]
        fps = float(doc["fps"])
    except (KeyError, TypeError, ValueError) as e:
        raise FormatError(f"{path / 'graph.json'}: malformed ({e})") from e
    npz = path / "graph.npz"
    try:
        with np.load(npz) as z:
            edges = EdgeArrays.from_npz(z)
            default_next = z["default_next"]
            nxt = z["next_edge"]
            dist = z["dist_to_motion"]
    except (OSError, KeyError, ValueError) as e:
        raise FormatError(f"{npz}: unreadable or incomplete ({e})") from e
    N, M, E = sum(frames), len(motions), len(edges)
    if (default_next.shape != (N,) or nxt.shape != (N, M) or dist.shape != (N, M)
            or len(edges.warp_offsets) != E + 1 or int(edges.warp_offsets[-1]) != len(
                edges.warp_u) or doc.get("num_edges", E) != E):
        raise FormatError(f"{npz}: arrays do not match graph.json ({N} nodes, {M} motions)")
    if E and (edges.src.min() < 0 or edges.dst.max() >= N or default_next.max() >= E
              or nxt.max() >= E):
        raise FormatError(f"{npz}: edge indices out of range")
    meta = {k: v for k, v in doc.items()
            if k not in ("format", "version", "fps", "motions", "num_nodes", "num_edges")}
    return MotionGraph(motions, frames, fps, edges, default_next, nxt, dist, meta)


def describe(path: str | Path) -> dict[str, Any]:
    """`dynsurf info GRAPH`: nodes, edges per kind, edges per node, strongly connected
    components, cheapest transition between each pair of motions, reachability."""
    from dynsurf.graph.prune import strongly_connected

    path = Path(path)
    g = load_graph(path)
    E = g.edges
    kinds = {k: int((E.kind == i).sum()) for i, k in enumerate(KINDS)}
    n_scc, labels = strongly_connected(E, g.num_nodes)
    sizes = np.bincount(labels)
    cheapest = g.cheapest_transitions()
    meta = g.meta
    motions = []
    for a, m in enumerate(g.motions):
        clip = next((c for c in meta.get("clips", []) if c.get("motion") == m), {})
        row = {
            b: (None if not np.isfinite(cheapest[a, j]) else round(float(cheapest[a, j]), 6))
            for j, b in enumerate(g.motions) if j != a
        }
        route = {
            b: (None if not np.isfinite(g.dist_to_motion[g.offsets[m], j])
                else round(float(g.dist_to_motion[g.offsets[m], j]), 6))
            for j, b in enumerate(g.motions) if j != a
        }
        motions.append({
            "name": m, "frames": g.frames[a], "offset": g.offsets[m],
            "cyclic": clip.get("cyclic"), "loop": clip.get("loop"),
            "cheapest_transition_to": row, "route_cost_from_first_frame": route,
        })
    before = meta.get("edges_before", {})
    return {
        "kind": "graph",
        "path": str(path),
        "format_version": GRAPH_VERSION,
        "nodes": g.num_nodes,
        "edges": {"total": len(E), **kinds},
        "edges_per_node": len(E) / max(g.num_nodes, 1),
        "transitions_per_node": kinds["transition"] / max(g.num_nodes, 1),
        "edges_before_pruning": before,
        "strongly_connected": {
            "components": n_scc, "largest": int(sizes.max()) if len(sizes) else 0,
            "nodes_outside_largest": int(g.num_nodes - (sizes.max() if len(sizes) else 0)),
        },
        "fps": g.fps,
        "alpha": meta.get("alpha"),
        "blend_min_s": meta.get("blend_min_s"),
        "blend_max_s": meta.get("blend_max_s"),
        "source": meta.get("source", {}),
        "motions": motions,
        "reachability": meta.get("reachability", {}),
        "warnings": [problem_line(p) for p in meta.get("reachability", {}).get("problems", [])],
    }


def problem_line(p: dict[str, Any]) -> str:
    if p.get("stranded"):
        return f"motion {p['motion']!r} is stranded: {p['why']}"
    return (f"motion {p['motion']!r} cannot be reached from "
            f"{', '.join(map(repr, p['unreachable_from']))}: {p['why']}")
