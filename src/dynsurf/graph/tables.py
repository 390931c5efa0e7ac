"""Stage 5 of the graph build (docs/graph.md, Sec 4.5), after pruning: the tables the
queries answer from -- next hop and distance to every motion, each node's default
continuation, the strongly connected components."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynsurf.graph.edges import EdgeArrays
from dynsurf.graph.frame_index import FrameIndex
from dynsurf.graph.prune import find_edges, next_hop_tables, strongly_connected

__all__ = ["QueryTables", "query_tables"]


@dataclass
class QueryTables:
    """Stage 5 (Sec 4.5), after pruning: what the queries answer from (N nodes, M motions)."""

    next_edge: np.ndarray  # (N, M) int64 first edge of the cheapest route (-1: none)
    dist_to_motion: np.ndarray  # (N, M) float64 its cost (inf: unreachable)
    default_next: np.ndarray  # (N,) int64 edge of each node's default continuation
    components: int  # strongly connected components of the node graph


def query_tables(edges: EdgeArrays, index: FrameIndex, defaults: dict[int, int]) -> QueryTables:
    """The next-hop tables `(N, M)`, default continuations `(N,)` and components of the
    pruned `edges` (`defaults`: node -> target of its non-step default, as in `Endings`)."""
    F = index.num_frames
    nxt, dist = next_hop_tables(edges, F, index.seq_id, len(index.frames))
    default_next = _default_table(edges, F, index.steps(), defaults)
    n_scc, _ = strongly_connected(edges, F)
    return QueryTables(nxt, dist, default_next, n_scc)


def _default_table(
    edges: EdgeArrays, F: int, steps: np.ndarray, defaults: dict[int, int]
) -> np.ndarray:
    """`(F,)` int64: per node the edge of its default continuation -- its step, or the loop,
    exit or hold in `defaults` (node -> target)."""
    out = np.full(F, -1, np.int64)
    out[steps] = find_edges(edges, F, steps, steps + 1)
    if defaults:
        nodes = np.array(sorted(defaults))
        dsts = np.array([defaults[n] for n in nodes])
        out[nodes] = find_edges(edges, F, nodes, dsts)
    assert (out >= 0).all(), "every node has a default continuation"
    return out
