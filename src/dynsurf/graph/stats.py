"""The graph build's figures as typed records: what `dynsurf graph` prints and a library
caller reads (`GraphStats`), instead of string keys into graph.json's build record. The
record itself (graph.json `alpha`, `edges_before`, ...) is written from the same values."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynsurf.graph.edges import EdgeArrays, EdgeKind
from dynsurf.graph.graph_file import ReachabilityProblem
from dynsurf.graph.motion_graph import MotionGraph
from dynsurf.graph.prune import motion_reachability

__all__ = ["EdgeCounts", "GraphStats", "reachability_report"]


@dataclass(frozen=True)
class EdgeCounts:
    """How many edges of each kind a graph has, and per node (before or after pruning)."""

    total: int
    step: int
    loop: int
    transition: int
    per_node: float

    @classmethod
    def of(cls, edges: EdgeArrays, num_nodes: int) -> EdgeCounts:
        """The counts of `edges` over a graph of `num_nodes` nodes."""
        kinds = {k.label: int((edges.kind == k).sum()) for k in EdgeKind}
        return cls(len(edges), kinds["step"], kinds["loop"], kinds["transition"],
                   len(edges) / max(num_nodes, 1))

    def as_json(self) -> dict[str, Any]:
        """graph.json's `edges_before` / `edges_after` (its key order)."""
        return {"total": self.total, "step": self.step, "loop": self.loop,
                "transition": self.transition, "per_node": self.per_node}


@dataclass(frozen=True)
class GraphStats:
    """The figures of one build (docs/graph.md): the blend cost weight, the windows in
    frames, the candidates evaluated, the edges before and after pruning, which clips loop,
    the wall time, and the reachability problems (each a graph.json `reachability` entry)."""

    alpha: float
    b_min: int
    b_max: int
    evaluated: int
    edges_before: EdgeCounts
    edges_after: EdgeCounts
    cyclic: tuple[str, ...]
    total_s: float
    problems: tuple[ReachabilityProblem, ...]


def reachability_report(g: MotionGraph) -> dict[str, Any]:
    """Which motions cannot reach which, and why (for the CLI warning and `dynsurf info`)."""
    node_motion = np.repeat(np.arange(len(g.motions)), g.frames)
    reach = motion_reachability(g.dist_to_motion, node_motion)
    np.fill_diagonal(reach, True)
    cheapest = g.cheapest_transitions()
    problems: list[ReachabilityProblem] = []
    for b, mb in enumerate(g.motions):
        unreached_from = [g.motions[a] for a in range(len(g.motions)) if not reach[a, b]]
        if unreached_from:
            into = np.isfinite(np.delete(cheapest[:, b], b)).any()
            why = ("it has transitions in, but only from motions these cannot reach"
                   if into else "no transition into it survived (none below the cost bound)")
            problems.append({"motion": mb, "unreachable_from": unreached_from, "why": why})
    for a, ma in enumerate(g.motions):
        if not reach[a].all() and not np.isfinite(np.delete(cheapest[a], a)).any():
            problems.append({"motion": ma, "stranded": True,
                             "why": "no transition out of it survived (none below the cost "
                                    "bound)"})
    return {"all_reachable": bool(reach.all()), "problems": problems}


def cyclic_motions(motions: Sequence[str], cyclic: Sequence[bool]) -> tuple[str, ...]:
    """The names among `motions` whose clip loops (`cyclic`, one flag per motion)."""
    return tuple(m for m, c in zip(motions, cyclic, strict=True) if c)
