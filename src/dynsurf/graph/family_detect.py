"""Finding and checking motion families (docs/graph.md "Motion families"): the last stage of
`build_graph`. A member's loop cycle comes from its loop edge, its speed and turn from its root
path and body, its phase map from the DTW alignment of its cycle to the reference's on the
graph's own similarity (graph/families.py holds the `Family` record they make)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynsurf.data.axes import parse_up_axis, up_index
from dynsurf.errors import InputError
from dynsurf.graph.dtw import best_transitions
from dynsurf.graph.edges import LOOP, STEP, EdgeArrays
from dynsurf.graph.families import TURN_MEMBER_DEG_S, Family, member_yaw
from dynsurf.graph.similarity import motion_features, raw_similarity, scale, select_vertices
from dynsurf.manifest import valid_name

__all__ = [
    "MATCH_FACTOR", "MIN_TRAVEL", "STEADY_CV", "TURN_CYCLE_SECONDS", "TURN_CYCLE_VERTICES",
    "FamilySource", "align_cycles",
    "check_family_names", "cycle_of_loop", "cycle_turn", "detect_families",
    "parse_family_spec", "root_speed", "root_steadiness", "turn_back", "turning_cycle",
]

#: a member must travel: mean speed above this many character sizes per second (the Player's
#: `_MIN_TRAVEL`, synth/player.py; a test keeps them equal)
MIN_TRAVEL = 0.05
#: automatic families: two cycles align when the mean similarity along their DTW warp
#: (C_d / C_l, normalised units) is at most this times the median C_d / C_l of the graph's
#: transitions (the blends the graph already accepts)
MATCH_FACTOR = 1.5
#: automatic families: a member's root must travel steadily, the coefficient of variation of
#: its frame-to-frame horizontal speed over the cycle at most this (a walk or run: about
#: 0.13 in the sample; a jump's burst 0.8, a dance 0.45): a blend of steady members at any
#: weight then travels steadily at the mixed speed
STEADY_CV = 0.3
#: a turning cycle (`turning_cycle`) is at most this long and starts this early, seconds
TURN_CYCLE_SECONDS = 4.0
#: `turning_cycle` matches bodies on at most this many vertices
TURN_CYCLE_VERTICES = 512
#: DTW cells (reference frames x member frames x rotations) `align_cycles` solves at once
_ALIGN_CELLS = 1 << 22
#: horizontal axes (h1, h2) with h1 x h2 = up, as synth/root_motion.py: positive yaw turns h1
#: towards h2, counter-clockwise seen from above
_HORIZONTAL = {"y": (0, 2, -1.0), "z": (0, 1, 1.0), "x": (1, 2, 1.0)}


# ---------------------------------------------------------------------------------------------
# Root motion of a cycle


def _ground(points: np.ndarray, up_axis: str) -> np.ndarray:
    """`(T, 3)` points -> `(T, 2)` ground-plane coordinates (h1, h2)."""
    i1, i2, sign = _HORIZONTAL[parse_up_axis(up_axis)]
    p = np.asarray(points, np.float64)
    return np.stack([p[:, i1], sign * p[:, i2]], axis=1)


def root_speed(root: np.ndarray, cycle: tuple[int, int], fps: float, up_axis: str) -> float:
    """Mean horizontal speed (units / s) of the `(T, 3)` root over the cycle [start, end):
    the ground path from frame start to frame end (end - start steps; frame end exists when
    the loop's source window starts there, else the last step is left out) over its time."""
    start, end = cycle
    stop = min(end, len(root) - 1)
    g = _ground(root[start : stop + 1], up_axis)
    steps = len(g) - 1
    if steps < 1:
        return 0.0
    return float(np.linalg.norm(np.diff(g, axis=0), axis=1).sum() / steps * fps)


def cycle_turn(frames: np.ndarray, cycle: tuple[int, int], fps: float, up_axis: str) -> float:
    """Mean yaw rate (deg / s, counter-clockwise seen from above positive) of a member over
    its cycle, from its `(T, N, 3)` centred frames: the rotation about the up axis that best
    maps the body at the cycle's start onto the body at frame `end` (least squares, as
    synth/root_motion.py `fit_yaw`), over the cycle's duration. The body, not the root path,
    because the path sways left and right with every step while the body's heading after a
    whole cycle is the captured turn (0 for a straight walk: its loop matches frame end to
    frame start)."""
    start, end = cycle
    end = min(end, len(frames) - 1)
    if end <= start:
        return 0.0
    a = _ground(np.asarray(frames[end], np.float64), up_axis)
    b = _ground(np.asarray(frames[start], np.float64), up_axis)
    a = a - a.mean(axis=0)
    b = b - b.mean(axis=0)
    ang = math.atan2(float((b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0]).sum()), float((b * a).sum()))
    return math.degrees(ang) / ((end - start) / fps)


def root_steadiness(root: np.ndarray, cycle: tuple[int, int], up_axis: str) -> float:
    """Coefficient of variation (std / mean) of the `(T, 3)` root's frame-to-frame
    horizontal speed over the cycle (inf when it does not move)."""
    start, end = cycle
    g = _ground(root[start : min(end, len(root) - 1) + 1], up_axis)
    sp = np.linalg.norm(np.diff(g, axis=0), axis=1)
    m = float(sp.mean()) if len(sp) else 0.0
    return float(sp.std()) / m if m > 0 else math.inf


def cycle_of_loop(edges: EdgeArrays, loop_pair: Sequence[int], offset: int
                  ) -> tuple[int, int] | None:
    """Loop cycle [start, end) (local frames) of the loop edge u -> v (global `loop_pair`,
    its motion starting at global node `offset`): the loop blends the source window from u
    into the target window ending at v, whose first frames match (both warps start at 0), so
    frame u follows frame u - 1 the way frame v - b_v + 1 does: the cycle is
    [v - b_v + 1, u). None when the graph holds no such loop edge."""
    u, v = int(loop_pair[0]), int(loop_pair[1])
    hit = np.nonzero((edges.src == u) & (edges.dst == v) & (edges.kind == LOOP))[0]
    if not len(hit):
        return None
    b_v = int(edges.b_v[hit[0]])
    start, end = v - b_v + 1 - offset, u - offset
    return (start, end) if end - start >= 2 and start >= 0 else None


def _yaw_points(points: np.ndarray, angle: float, up_axis: str) -> np.ndarray:
    """`(..., 3)` points turned by `angle` radians about the up axis (h1 towards h2)."""
    i1, i2, sign = _HORIZONTAL[parse_up_axis(up_axis)]
    p = np.array(points, np.float64)
    a, b = p[..., i1].copy(), sign * p[..., i2]
    c, s = math.cos(angle), math.sin(angle)
    p[..., i1] = c * a - s * b
    p[..., i2] = sign * (s * a + c * b)
    return p


def turn_back(frames: np.ndarray, cycle: tuple[int, int], turn_deg_s: float, fps: float,
              up_axis: str) -> np.ndarray:
    """The cycle's `(L, N, 3)` centred frames of a turning member turned back by the heading
    it has reached at each frame (`member_yaw`): what the Player blends, all facing as the
    cycle's first frame. A straight member's frames come back unchanged."""
    start, end = cycle
    out = np.asarray(frames[start:end], np.float64)
    if member_yaw(turn_deg_s, start + 1, start, fps) == 0.0:
        return out
    return np.stack([_yaw_points(out[j], -member_yaw(turn_deg_s, start + j, start, fps),
                                 up_axis) for j in range(len(out))])


def turning_cycle(frames: np.ndarray, up_axis: str, raw_min: float, raw_max: float, fps: float,
                  min_length: int = 8) -> tuple[tuple[int, int], float] | None:
    """The loop cycle [start, end) of a motion that turns as it goes, and its cost, from its
    `(T, K, 3)` centred frames (a vertex subset): the frame pair (start, end) whose bodies
    match best *after* the rotation about the up axis that maps one onto the other (a
    turning clip never comes back to its captured heading, so the graph's loops, which
    compare bodies unrotated, miss it). The cost is the graph's frame similarity (mean
    position + velocity distance, normalised by `raw_min`, `raw_max`) between frame end and
    the turned frame start. The cycle is at least `min_length` frames and half the motion
    (or half of `TURN_CYCLE_SECONDS`) long, at most `TURN_CYCLE_SECONDS`, and starts in the
    first `TURN_CYCLE_SECONDS`; the
    match is measured on at most `TURN_CYCLE_VERTICES` vertices (evenly spread). None when
    the motion is too short."""
    x = np.asarray(frames, np.float64)
    if x.shape[1] > TURN_CYCLE_VERTICES:
        x = x[:, np.linspace(0, x.shape[1] - 1, TURN_CYCLE_VERTICES).round().astype(np.int64)]
    T = len(x)
    if T < 3:
        return None
    v = np.concatenate([x[1:2] - x[:1], np.diff(x, axis=0)])  # (T, K, 3) backward differences
    span = max(min_length, int(round(TURN_CYCLE_SECONDS * fps)))
    low = max(min_length, min((T - 1) // 2, span // 2))
    g = np.stack([_ground(f, up_axis) for f in x])  # (T, K, 2)
    g = g - g.mean(axis=1, keepdims=True)
    best: tuple[float, int, int] | None = None
    for start in range(min(T, span)):
        ends = np.arange(start + low, min(T, start + span + 1))
        if not len(ends):
            break
        a, b = g[ends], g[start]  # (E, K, 2), (K, 2)
        ang = np.arctan2((b[:, 0] * a[..., 1] - b[:, 1] * a[..., 0]).sum(axis=1),
                         (b * a).sum(axis=(1, 2)))  # (E,) yaw mapping start onto each end
        xs = np.stack([_yaw_points(x[start], float(t), up_axis) for t in ang])  # (E, K, 3)
        vs = np.stack([_yaw_points(v[start], float(t), up_axis) for t in ang])
        cost = (np.linalg.norm(x[ends] - xs, axis=2)
                + np.linalg.norm(v[ends] - vs, axis=2)).mean(axis=1)  # (E,)
        i = int(np.argmin(cost))
        if best is None or float(cost[i]) < best[0]:
            best = (float(cost[i]), start, int(ends[i]))
    if best is None:
        return None
    norm = (best[0] - raw_min) / (raw_max - raw_min) if raw_max > raw_min else 0.0
    return (best[1], best[2]), max(norm, 0.0)


# ---------------------------------------------------------------------------------------------
# Alignment


def align_cycles(ref_feats: np.ndarray, mem_feats: np.ndarray, raw_min: float, raw_max: float,
                 alpha: float) -> tuple[np.ndarray, float]:
    """Phase of each member cycle frame, `(L_m,)` float64 (module docstring), and the mean
    similarity C_d / C_l along the best warp, from the `(6, L_ref, K)` and `(6, L_m, K)`
    features (graph/similarity.py `motion_features`, cut to the cycles) and the graph's
    normalisation (raw_min, raw_max) and alpha.

    The member cycle may start anywhere in the step: every rotation k of it is aligned to the
    reference cycle by the project's DTW (`best_transitions` with both windows fixed to the
    whole cycles: the warp goes from (ref 0, member k) to (ref L_ref - 1, member k - 1)), and
    the rotation of lowest cost C_e wins."""
    Lr, Lm = ref_feats.shape[1], mem_feats.shape[1]
    doubled = np.concatenate([mem_feats, mem_feats], axis=1)  # (6, 2 Lm, K): rotations
    feats = np.ascontiguousarray(np.concatenate([ref_feats, doubled], axis=1))
    F = Lr + 2 * Lm
    S = scale(raw_similarity(feats), raw_min, raw_max)
    seq_start = np.where(np.arange(F) < Lr, 0, Lr)
    seq_end = np.where(np.arange(F) < Lr, Lr - 1, F - 1)
    k = np.arange(Lm)
    u = np.zeros(Lm, np.int64)
    v = Lr + k + Lm - 1  # the member window [Lr + k, Lr + k + Lm - 1]
    # each rotation's programme holds Lr x Lm cells: bound the cells solved at once
    chunk = max(1, _ALIGN_CELLS // (Lr * Lm))
    r = best_transitions(S, u, v, seq_start, seq_end, alpha, (Lr, Lr), (Lm, Lm), chunk=chunk)
    best = int(np.argmin(r.cost))
    if not np.isfinite(r.cost[best]):
        raise InputError("the cycles could not be aligned")
    a, b = int(r.warp_offsets[best]), int(r.warp_offsets[best + 1])
    wu, wv = r.warp_u[a:b].astype(np.int64), r.warp_v[a:b].astype(np.int64)
    # member frame (k + j) mod Lm aligns to the reference frames wu where wv == j (a
    # contiguous run): its phase is their mean, then made strictly increasing where two
    # member frames share one reference frame
    ph = np.bincount(wv, wu, Lm) / np.bincount(wv, minlength=Lm) / Lr  # (Lm,) non-decreasing
    ph = _strictly_increasing(ph)
    phase = np.empty(Lm)
    phase[(k + best) % Lm] = ph  # back to cycle order: member frame (best + j) % Lm
    # cycle order: frames best..Lm-1 have phases ph[0..], frames 0..best-1 come after a wrap
    p0 = phase[0]
    out = np.where(phase < p0, phase + 1.0, phase) if best else phase
    shift = math.floor(out[0])
    out = out - shift
    return out, float(r.c_d[best] / max(int(r.c_l[best]), 1))


def _strictly_increasing(ph: np.ndarray) -> np.ndarray:
    """`(L,)` non-decreasing phases in [0, 1) made strictly increasing: each run of equal
    values spread evenly up to the next distinct value (1 after the last)."""
    out = ph.copy()
    L = len(ph)
    i = 0
    while i < L:
        j = i
        while j + 1 < L and ph[j + 1] == ph[i]:
            j += 1
        nxt = ph[j + 1] if j + 1 < L else 1.0
        n = j - i + 1
        out[i : j + 1] = ph[i] + (nxt - ph[i]) * np.arange(n) / n
        i = j + 1
    return out


# ---------------------------------------------------------------------------------------------
# Finding families


@dataclass
class FamilySource:
    """What families are measured on: the graph's motions' centred frames and root paths."""

    motions: list[str]
    frames: list[int]
    fps: float
    up_axis: str
    read: Callable[[str], np.ndarray]  # motion -> (T, N, 3) centred frames
    roots: Mapping[str, np.ndarray]  # motion -> (T, 3) root trajectory
    num_vertices: int

    def size(self) -> float:
        """The character's size, as the Player measures it (synth/player.py): the height
        range of all roots plus half the extent of the first frame."""
        ui = up_index(self.up_axis)
        h = np.concatenate([np.asarray(self.roots[m], np.float64)[:, ui] for m in self.motions])
        first = np.asarray(self.read(self.motions[0])[0], np.float64)
        return float(np.ptp(h)) + float(np.abs(first).max())


def parse_family_spec(specs: Sequence[str]) -> dict[str, list[str]]:
    """`--family NAME=m1,m2` values -> {name: [members]} (one clear error per bad value)."""
    out: dict[str, list[str]] = {}
    for s in specs:
        name, eq, rest = s.partition("=")
        name = name.strip()
        members = [m.strip() for m in rest.split(",")]
        if not eq or not valid_name(name):
            raise InputError(f"--family {s!r}: expected NAME=motion1,motion2 (NAME letters, "
                             "digits, '_', '.', '-')")
        if "" in members and rest.strip():  # `walk,run,` or `walk,,run`: a motion left out?
            raise InputError(f"--family {s!r}: an empty motion name (a comma too many); "
                             "give NAME=motion1,motion2")
        members = [m for m in members if m]
        if len(members) < 2:
            raise InputError(f"--family {s!r}: a family needs at least two motions")
        if len(set(members)) != len(members):
            raise InputError(f"--family {s!r}: a motion is listed twice")
        if name in out:
            raise InputError(f"--family {name!r} given twice")
        taken = [m for m in members for ms in out.values() if m in ms]
        if taken:
            raise InputError(f"--family {s!r}: {', '.join(map(repr, taken))} already in "
                             "another family")
        out[name] = members
    return out


def check_family_names(declared: Mapping[str, Sequence[str]], motions: Sequence[str]) -> None:
    """Every declared family has two or more distinct members, each a motion of the input and
    in no other family (checked before the build)."""
    seen: dict[str, str] = {}
    for name, members in declared.items():
        if len(set(members)) < 2 or len(set(members)) != len(members):
            raise InputError(f"--family {name}: a family needs at least two distinct motions, "
                             f"got {', '.join(members)}")
        for m in members:
            if m in seen:
                raise InputError(f"--family {name}: motion {m!r} is already in family "
                                 f"{seen[m]!r}")
            seen[m] = name
            if m not in motions:
                raise InputError(f"--family {name}: no motion {m!r} in the input (it has: "
                                 f"{', '.join(motions)})")


def detect_families(
    src: FamilySource, edges: EdgeArrays, meta: Mapping[str, Any],
    declared: Mapping[str, Sequence[str]] | None = None,
) -> list[Family]:
    """The graph's families: the `declared` ones (each member checked: it exists, is cyclic
    with a loop edge, travels; one InputError each), and, when none are declared, the ones
    found automatically (docs/graph.md "Motion families"): among the cyclic, travelling
    motions not declared, greedily from the slowest, a motion joins a family when its cycle
    travelling steadily (STEADY_CV), a motion joins a family when its cycle
    aligns to the family reference's with a mean DTW similarity at most MATCH_FACTOR times
    the median C_d / C_l of the graph's transitions; families of one motion are dropped.
    Then each motion that turns (|turn| >= TURN_MEMBER_DEG_S) with a `turning_cycle` (a
    graph loop cannot be found for it) and travels steadily joins the family whose reference
    its turned-back cycle (`turn_back`) aligns to best, under the same threshold. The
    reference is the slowest straight member.
    `edges` and `meta` are the built graph's (its loops, clips, alpha, similarity scale)."""
    offsets = dict(zip(src.motions, np.concatenate([[0], np.cumsum(src.frames)])[:-1].tolist(),
                       strict=True))
    clips = {c.get("motion"): c for c in meta.get("clips", [])}
    sim = meta.get("similarity", {})
    raw_min, raw_max = float(sim["raw_min"]), float(sim["raw_max"])
    alpha = float(meta["alpha"])
    params = meta.get("params", {})
    vidx = select_vertices(src.num_vertices, params.get("vertices"), int(params.get("seed", 0)))
    min_speed = MIN_TRAVEL * src.size()

    threshold = MATCH_FACTOR * _typical_transition(edges)
    sub = None if len(vidx) == src.num_vertices else vidx

    def looped(m: str) -> tuple[int, int] | None:
        c = clips.get(m, {})
        if not c.get("cyclic") or not c.get("loop"):
            return None
        return cycle_of_loop(edges, c["loop"], int(offsets[m]))

    turning_cache: dict[str, tuple[tuple[int, int], float] | None] = {}

    def turning(m: str) -> tuple[tuple[int, int], float] | None:
        """A turning cycle of a motion the graph found no loop for, with its cost."""
        if m not in turning_cache:
            f = np.asarray(src.read(m))
            turning_cache[m] = turning_cycle(f if sub is None else f[:, sub], src.up_axis,
                                             raw_min, raw_max, src.fps)
        return turning_cache[m]

    def turn_of(m: str, cyc: tuple[int, int]) -> float:
        return cycle_turn(src.read(m), cyc, src.fps, src.up_axis)

    def cycle(m: str) -> tuple[int, int] | None:
        c = looped(m)
        if c is not None:
            return c
        t = turning(m)
        return t[0] if t is not None and abs(turn_of(m, t[0])) >= TURN_MEMBER_DEG_S else None

    def speed(m: str, cyc: tuple[int, int]) -> float:
        return root_speed(np.asarray(src.roots[m]), cyc, src.fps, src.up_axis)

    feats_cache: dict[str, np.ndarray] = {}

    def feats(m: str, cyc: tuple[int, int]) -> np.ndarray:
        """Features of the member's cycle, a turning member's turned back (`turn_back`)."""
        if m not in feats_cache:
            turn = turn_of(m, cyc)
            if abs(turn) >= TURN_MEMBER_DEG_S:
                back = turn_back(src.read(m), cyc, turn, src.fps, src.up_axis)
                f = motion_features([back.astype(np.float32)], sub)
            else:
                f = motion_features([src.read(m)], sub)[:, cyc[0] : cyc[1]]
            feats_cache[m] = np.ascontiguousarray(f)
        return feats_cache[m]

    def make(name: str, members: list[str], cycles: dict[str, tuple[int, int]],
             is_declared: bool) -> Family:
        members = sorted(members, key=lambda m: (speed(m, cycles[m]), m))
        turns = {m: turn_of(m, cycles[m]) for m in members}
        ref = next(m for m in members if abs(turns[m]) < TURN_MEMBER_DEG_S)
        phases, worst = [], 0.0
        for m in members:
            if m == ref:
                L = cycles[m][1] - cycles[m][0]
                phases.append(np.arange(L, dtype=np.float64) / L)
                continue
            ph, cost = align_cycles(feats(ref, cycles[ref]), feats(m, cycles[m]),
                                    raw_min, raw_max, alpha)
            phases.append(ph)
            worst = max(worst, cost)
        return Family(
            name, tuple(members), ref, tuple(cycles[m] for m in members), tuple(phases),
            tuple(speed(m, cycles[m]) for m in members), tuple(turns[m] for m in members),
            is_declared, worst)

    out: list[Family] = []
    if declared:
        for name, members in declared.items():
            cycles = {}
            for m in members:
                if m not in offsets:
                    raise InputError(f"--family {name}: no motion {m!r} in the graph (it has: "
                                     f"{', '.join(src.motions)})")
                cyc = cycle(m)
                if cyc is None:
                    raise InputError(f"--family {name}: motion {m!r} is not cyclic (no loop "
                                     "edge in the graph, and no turning cycle): a family "
                                     "member must loop")
                if speed(m, cyc) < min_speed:
                    raise InputError(
                        f"--family {name}: motion {m!r} does not travel ({speed(m, cyc):.3g} "
                        f"units/s; a member needs more than {min_speed:.3g}, {MIN_TRAVEL} "
                        "character sizes per second)")
                cycles[m] = cyc
            if all(abs(turn_of(m, cycles[m])) >= TURN_MEMBER_DEG_S for m in members):
                raise InputError(f"--family {name}: every member turns (over "
                                 f"{TURN_MEMBER_DEG_S:g} deg/s): a family needs a straight "
                                 "member to blend the turning ones with")
            out.append(make(name, list(members), cycles, True))
        return out
    cands, turners = {}, {}
    for m in src.motions:
        cyc = looped(m)
        if cyc is None:
            whole = (0, src.frames[src.motions.index(m)] - 1)
            if (speed(m, whole) < min_speed or root_steadiness(
                    np.asarray(src.roots[m]), whole, src.up_axis) > STEADY_CV):
                continue  # a turning cycle must travel steadily: not worth searching
            t = turning(m)
            if t is None or t[1] > threshold or abs(turn_of(m, t[0])) < TURN_MEMBER_DEG_S:
                continue
            cyc = t[0]
        if (speed(m, cyc) >= min_speed
                and root_steadiness(np.asarray(src.roots[m]), cyc, src.up_axis) <= STEADY_CV):
            if abs(turn_of(m, cyc)) >= TURN_MEMBER_DEG_S:
                turners[m] = cyc
            else:
                cands[m] = cyc
    order = sorted(cands, key=lambda m: (speed(m, cands[m]), m))
    used: set[str] = set()
    for ref in order:
        if ref in used:
            continue
        group = [ref]
        for m in order:
            if m in used or m in group:
                continue
            _, cost = align_cycles(feats(ref, cands[ref]), feats(m, cands[m]),
                                   raw_min, raw_max, alpha)
            if cost <= threshold:
                group.append(m)
        if len(group) >= 2:
            used.update(group)
            name = "locomotion" if not out else f"locomotion{len(out) + 1}"
            out.append(make(name, group, {m: cands[m] for m in group}, False))
    # turning motions join the family whose reference their turned-back cycle matches best
    for m in sorted(turners):
        costs = [align_cycles(feats(f.reference, f.cycle(f.reference)), feats(m, turners[m]),
                              raw_min, raw_max, alpha)[1] for f in out]
        if costs and min(costs) <= threshold:
            i = int(np.argmin(costs))
            f = out[i]
            cycs = dict(zip(f.members, f.cycles, strict=True))
            cycs[m] = turners[m]
            out[i] = make(f.name, [*f.members, m], cycs, False)
    return out


def _typical_transition(edges: EdgeArrays) -> float:
    """Median C_d / C_l of the graph's transition and loop edges (normalised units)."""
    blend = (edges.kind != STEP) & (edges.c_l > 0)
    if not blend.any():
        return 0.0
    return float(np.median(edges.c_d[blend] / edges.c_l[blend]))


