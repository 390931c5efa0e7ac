"""Stage 4 of the graph build (docs/graph.md, Sec 4.2): what each clip does when left alone
-- its loop (cyclic) or exit, and the holds of the clips' last frames (`clip_endings`) --
and every edge before pruning, steps included (`collect_edges`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dynsurf.graph.dtw import best_transitions
from dynsurf.graph.edges import LOOP, STEP, TRANSITION, EdgeArrays, edge_cost
from dynsurf.graph.frame_index import FrameIndex
from dynsurf.graph.loops import ClipEnding, choose_loop, hold_edges, loop_region
from dynsurf.graph.similarity import SimilarityRegions, as_regions

__all__ = ["Endings", "clip_endings", "collect_edges"]


@dataclass
class Endings:
    """Stage 4 (Sec 4.2): what each clip does when left alone."""

    clips: list[ClipEnding]  # per motion
    edges: EdgeArrays  # the loops and exits (in clip order), then the holds: all protected
    defaults: dict[int, int]  # node -> target of its non-step default continuation


def clip_endings(
    S: np.ndarray | SimilarityRegions, index: FrameIndex, transitions: EdgeArrays,
    alpha: float, windows: tuple[int, int], cyclic_factor: float,
    progress: Callable[[int, int], None] | None = None,
) -> Endings:
    """Per clip its loop (cyclic) or exit (not cyclic), then the hold edges of the clips' last
    frames (graph/loops.py); `S` `(F, F)` or regions (read in pieces: each clip's loop
    block a block of pairs at a time, its tail rows and last row), `transitions` the kept
    ones of stage 3 (those inside a clip's loop region bound its loop search).
    `progress(done, total)` counts loop pairs."""
    S = as_regions(S)
    parts: list[EdgeArrays] = []
    clips: list[ClipEnding] = []
    defaults: dict[int, int] = {}
    regions = [loop_region(*index.clip(s), windows[0]) for s in range(len(index.frames))]
    total = sum(len(us) * len(vs) for us, vs in regions)
    done = 0
    if progress is not None:
        progress(0, total)
    for s in range(len(index.frames)):
        start, end = index.clip(s)
        us, vs = regions[s]
        ending = choose_loop(S, start, end, index.seq_start, index.seq_end, alpha, windows,
                             cyclic_factor, _loop_bound(transitions, us, vs),
                             _offset(progress, done, total))
        done += len(us) * len(vs)
        loop = ending.loop
        if ending.cyclic:
            assert loop is not None
            parts.append(loop.with_kind(LOOP))
            defaults[int(loop.src[0])] = int(loop.dst[0])
        else:
            if loop is not None and int(loop.src[0]) == end:  # a rejected wrap cut is no exit
                loop = None
            ex = _best_exit(S, s, start, end, index, transitions, alpha, windows, loop)
            if ex is not None:
                parts.append(ex.with_kind(TRANSITION))
                ending.exit_node = int(ex.src[0])
                defaults[int(ex.src[0])] = int(ex.dst[0])
        clips.append(ending)
    holds = _holds(S, clips, index, alpha, windows[0])
    for h in holds:
        defaults[int(h.src[0])] = int(h.dst[0])
    return Endings(clips, EdgeArrays.concat(parts + holds), defaults)


def _offset(progress: Callable[[int, int], None] | None, at: int,
            total: int) -> Callable[[int, int], None] | None:
    """`progress` of one clip's share of a stage: its (done, of) as (at + done, total)."""
    if progress is None:
        return None
    report = progress
    return lambda done, of: report(at + done, total)


def _loop_bound(transitions: EdgeArrays, us: np.ndarray, vs: np.ndarray) -> float:
    """The cheapest of `transitions` from a frame of `us` to one of `vs` (`(n,)` runs of
    frames, a clip's loop region): the cost of a pair the loop search evaluates, so a bound
    on its result (inf: none there)."""
    if len(us) == 0 or len(vs) == 0:
        return float("inf")
    src, dst = transitions.src, transitions.dst
    inside = ((src >= us[0]) & (src <= us[-1]) & (dst >= vs[0]) & (dst <= vs[-1])
              & (dst < src))
    return float(transitions.cost[inside].min()) if inside.any() else float("inf")


def collect_edges(
    index: FrameIndex, alpha: float, transitions: EdgeArrays, endings: Endings,
) -> tuple[EdgeArrays, np.ndarray]:
    """Every edge before pruning -- the steps, the kept transitions, the loops, exits and
    holds -- one per (src, dst): protected ones (steps, loops, exits, holds) first, then the
    cheapest. Returns the edges sorted by (src, dst) and their `(E,)` bool `protect` flags."""
    steps = _step_edges(index.steps(), alpha)
    edges = EdgeArrays.concat([steps, transitions, endings.edges])
    protect = np.concatenate([np.ones(len(steps), bool), np.zeros(len(transitions), bool),
                              np.ones(len(endings.edges), bool)])
    src, dst = edges.src.astype(np.int64), edges.dst.astype(np.int64)
    order = np.lexsort((edges.cost, ~protect, dst, src))
    key = src[order] * (int(dst.max()) + 1) + dst[order]
    first = np.ones(len(order), bool)
    first[1:] = key[1:] != key[:-1]
    keep = order[first]
    keep = keep[np.lexsort((dst[keep], src[keep]))]
    return edges.select(keep), protect[keep]


def _step_edges(src: np.ndarray, alpha: float) -> EdgeArrays:
    """Steps u -> u + 1 for the `(n,)` frames `src`: C_d = 0, C_l = b_u = b_v = 1, warp [0]."""
    n = len(src)
    one = np.ones(n, np.int32)
    z = np.zeros(n, np.int32)
    return EdgeArrays(
        src.astype(np.int32), (src + 1).astype(np.int32), np.full(n, STEP, np.int8),
        np.full(n, edge_cost(0.0, 1, alpha)), np.zeros(n), one, one, one,
        np.arange(n + 1, dtype=np.int64), z, z.copy(),
    )


def _best_exit(
    sim: SimilarityRegions, s: int, start: int, end: int, index: FrameIndex,
    transitions: EdgeArrays, alpha: float, windows: tuple[int, int], loop: EdgeArrays | None,
) -> EdgeArrays | None:
    """Cheapest transition leaving the tail of a non-cyclic clip, among the
    evaluated candidates, the (rejected) loop, and the best diagonal match of each tail frame
    in every other clip; one edge, or None."""
    b_min, b_max = windows
    # the tail: the last third, or the last b_max frames if shorter, and at least the last
    # frame able to start a window -- a short clip still plays most of itself before it exits
    lo = min(max(start + (2 * (end - start + 1)) // 3, end - b_max + 1), end - b_min + 1)
    lo = max(lo, start)
    tu = transitions.src
    from_tail = np.nonzero((tu >= lo) & (tu <= end))[0]
    best: tuple[float, EdgeArrays] | None = None
    if len(from_tail):
        k = from_tail[int(np.argmin(transitions.cost[from_tail]))]
        best = (float(transitions.cost[k]), transitions.select([k]))
    if loop is not None and int(loop.src[0]) >= lo and (best is None or loop.cost[0] < best[0]):
        best = (float(loop.cost[0]), loop)
    # extra candidates: for each tail frame able to start a window, its best diagonal match
    us = np.arange(lo, end - b_min + 2)
    if len(us):
        F = sim.num_frames
        S = sim.region(lo, end + 1, 0, F)  # the tail rows: every window of every u here
        v_all = np.arange(F)
        valid_v = (v_all - b_min + 1 >= index.seq_start) & (index.seq_id != s)
        if valid_v.any():
            cand_v = []
            for u in us:
                d = np.zeros(F)
                for k in range(b_min):
                    cols = v_all - b_min + 1 + k
                    d += np.where(valid_v, S[u + k - lo, np.clip(cols, 0, F - 1)], np.inf)
                cand_v.append(int(np.argmin(d)))
            r = best_transitions(S, us, np.array(cand_v), index.seq_start, index.seq_end,
                                 alpha, windows, windows, origin=(lo, 0))
            k = int(np.argmin(r.cost))
            if np.isfinite(r.cost[k]) and (best is None or r.cost[k] < best[0]):
                best = (float(r.cost[k]), r.select([k]))
    return None if best is None else best[1]


def _holds(
    S: SimilarityRegions, endings: list[ClipEnding], index: FrameIndex, alpha: float, b_min: int,
) -> list[EdgeArrays]:
    """A hold edge from each clip's last frame (see loops.py) into the *body* of a clip --
    frames before that clip's loop or exit point -- so that default playback never cycles
    among clip tails. One single-edge record per clip that needs one."""
    frames = index.frames
    body: list[np.ndarray] = []
    for s, e in enumerate(endings):
        start = int(index.starts[s])
        last = e.exit_node - 1 if e.exit_node is not None else start + frames[s] - 2
        body.append(np.arange(start + b_min - 1, max(last, start + b_min - 1) + 1))
    out: list[EdgeArrays] = []
    for s, e in enumerate(endings):
        start, end = index.clip(s)
        if e.exit_node == end:  # the clip wraps: its last frame already has its loop
            continue
        if e.cyclic:  # back into its own loop region
            targets = body[s][body[s] <= start + frames[s] // 3]
        else:
            targets = np.concatenate([b for t, b in enumerate(body) if t != s] or [body[s]])
        if len(targets) == 0:
            targets = body[s]
        hv, hce, hcd = hold_edges(S, end, targets, alpha, b_min)
        out.append(EdgeArrays(
            np.array([end], np.int32), np.array([hv], np.int32),
            np.array([LOOP if e.cyclic else TRANSITION], np.int8), np.array([hce]),
            np.array([hcd]), np.array([b_min], np.int32), np.ones(1, np.int32),
            np.array([b_min], np.int32), np.array([0, b_min], np.int64),
            np.zeros(b_min, np.int32), np.arange(b_min, dtype=np.int32),
        ))
    return out
