"""The motion graph on disk, at the `MotionGraph` level: `save_graph`, `load_graph` and
`describe` (`dynsurf info GRAPH`). The directory format itself -- graph.json + graph.npz,
checked field by field on open -- is graph/graph_file.py (`KIND`, `SCHEMA`, `read_manifest`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dynsurf.graph.edges import KINDS
from dynsurf.graph.graph_file import GRAPH_VERSION, ClipRecord, ReachabilityProblem
from dynsurf.graph.motion_graph import MotionGraph
from dynsurf.graph.prune import strongly_connected
from dynsurf.manifest import JsonObject

__all__ = ["describe", "load_graph", "problem_line", "save_graph"]

#: the clip of a motion that graph.json's `clips` does not list (none recorded)
_NO_CLIP: ClipRecord = {}


def save_graph(graph: MotionGraph, path: str | Path, *, overwrite: bool = False) -> Path:
    """Write `graph` as the graph directory `path` (atomically; `overwrite` replaces only
    another graph)."""
    return graph.save(path, overwrite=overwrite)


def load_graph(path: str | Path) -> MotionGraph:
    """Open a graph directory (every field and array checked: a FormatError, never a crash
    later); the same as `MotionGraph.load(path)`."""
    return MotionGraph.load(path)


def describe(path: str | Path) -> JsonObject:
    """`dynsurf info GRAPH`: nodes, edges per kind, edges per node, strongly connected
    components, cheapest transition between each pair of motions, reachability, motion
    families (members, loop cycles, speeds in units/s, turn rates in deg/s)."""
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
        clips: list[ClipRecord] = meta.get("clips", [])
        clip = next((c for c in clips if c.get("motion") == m), _NO_CLIP)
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
        "families": [
            {"name": f.name, "members": list(f.members), "reference": f.reference,
             "cycles": [list(c) for c in f.cycles],
             "speeds": [round(s, 6) for s in f.speeds],
             "turns_deg_s": [round(t, 6) for t in f.turns],
             "declared": f.declared, "match_cost": round(f.match_cost, 6)}
            for f in g.families
        ],
        "warnings": [problem_line(p) for p in meta.get("reachability", {}).get("problems", [])],
    }


def problem_line(p: ReachabilityProblem) -> str:
    """One line for a `reachability.problems` entry (the CLI warning)."""
    if p.get("stranded"):
        return f"motion {p['motion']!r} is stranded: {p['why']}"
    return (f"motion {p['motion']!r} cannot be reached from "
            f"{', '.join(map(repr, p.get('unreachable_from', [])))}: {p['why']}")
