"""Motion families: captured motions of one kind (walk, run, ...) that a Player blends with
weights chosen to reach a requested speed or turn rate (4D Parametric Motion Graphs, Casas
et al. 2012-2013: time-aligned mesh sequences blended into a parametric motion space).

A family is members M_1..M_k, each a cyclic motion with its loop cycle [start, end) (local
frames of its best loop in the graph: frame end - 1 is followed by frame start), a reference
member, and per member

* `phase (L_m,)` float64: the phase of each cycle frame, from the DTW alignment of the
  member's cycle to the reference's (graph/dtw.py, the graph's own similarity and alpha). The
  reference's frame i has phase i / L_ref. A member's frame gets the phase of the reference
  frame it aligns to, made strictly increasing. The array is strictly increasing, starts in
  [0, 1) and spans less than one cycle (phase[-1] < phase[0] + 1): a member whose cycle starts
  at another point of the step than the reference's starts at phase[0] > 0 and its later
  frames go past 1 (read them modulo 1; `frame_at` and `phase_at` do).
* `speed` (mean horizontal root speed over the cycle, the character's units per second) and
  `turn` (mean yaw rate over the cycle, degrees per second, counter-clockwise seen from above
  positive: the body's heading change from the cycle's start to its end, `cycle_turn`).

Families are found automatically or declared (`dynsurf graph ... --family NAME=m1,m2`) by
graph/family_detect.py (the rule in docs/graph.md "Motion families"), stored in graph.json
(the records) + graph.npz (`family_phase`, every member's phase array concatenated), and read
back checked like the rest of the graph file (`families_from_json`). This module is the record
and its storage only, so loading a graph needs no similarity or DTW code."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypedDict

import numpy as np

from dynsurf.errors import FormatError, UnknownNameError

__all__ = ["TURN_MEMBER_DEG_S", "Family", "families_from_json", "families_to_json",
           "member_yaw"]

#: a member turning faster than this (deg / s, either way) is a turning member: its frames are
#: turned back by its captured heading before it is blended (`member_yaw`)
TURN_MEMBER_DEG_S = 10.0


def member_yaw(turn_deg_s: float, frame: float, start: int, fps: float) -> float:
    """Heading (radians, counter-clockwise seen from above) a turning member has reached at
    (fractional) local `frame` of its cycle starting at `start`: its mean yaw rate times the
    time since the cycle's start, 0 for a straight member. The Player turns the member's
    frames and velocities back by this, so every member faces alike when blended, and adds
    the yaw the member advanced to the world yaw (docs/steering.md "Turning members")."""
    if abs(turn_deg_s) < TURN_MEMBER_DEG_S:
        return 0.0
    return math.radians(turn_deg_s) * (frame - start) / fps


@dataclass(frozen=True)
class Family:
    """One motion family (module docstring). Members are sorted by speed, slowest first."""

    name: str
    members: tuple[str, ...]  # (k,) motion names, by increasing speed
    reference: str  # the member every phase is measured against
    cycles: tuple[tuple[int, int], ...]  # (k,) loop cycle [start, end), local frames
    phases: tuple[np.ndarray, ...]  # (k,) each (L_m,) float64, L_m = end - start
    speeds: tuple[float, ...]  # (k,) units / s
    turns: tuple[float, ...]  # (k,) deg / s, counter-clockwise positive
    declared: bool = False  # given with --family (else found automatically)
    match_cost: float = 0.0  # worst member's mean DTW similarity C_d / C_l to the reference

    def index(self, member: str) -> int:
        """Position of `member` in `members`."""
        try:
            return self.members.index(member)
        except ValueError:
            raise UnknownNameError(f"motion {member!r} is not in family {self.name!r} "
                                   f"(members: {', '.join(self.members)})") from None

    def cycle(self, member: str) -> tuple[int, int]:
        """Loop cycle [start, end) of `member`, local frames."""
        return self.cycles[self.index(member)]

    def phase(self, member: str) -> np.ndarray:
        """Phase of each cycle frame of `member`, `(L_m,)` float64 (module docstring)."""
        return self.phases[self.index(member)]

    def speed(self, member: str) -> float:
        return self.speeds[self.index(member)]

    def turn(self, member: str) -> float:
        return self.turns[self.index(member)]

    def turning(self, member: str) -> bool:
        """Whether `member` is a turning member (|turn| >= TURN_MEMBER_DEG_S)."""
        return abs(self.turn(member)) >= TURN_MEMBER_DEG_S

    @property
    def straight(self) -> tuple[str, ...]:
        """The members that do not turn, by increasing speed (what speed weights bracket)."""
        return tuple(m for m, t in zip(self.members, self.turns, strict=True)
                     if abs(t) < TURN_MEMBER_DEG_S)

    @property
    def speed_range(self) -> tuple[float, float]:
        """(slowest, fastest) straight member speed, units / s (turning members are blended
        for the turn, not the speed; a family of turning members only: all members)."""
        sp = [s for s, t in zip(self.speeds, self.turns, strict=True)
              if abs(t) < TURN_MEMBER_DEG_S] or list(self.speeds)
        return min(sp), max(sp)

    def frame_at(self, member: str, phi: float) -> tuple[int, int, float]:
        """The captured frames of `member` at phase `phi` (taken modulo 1): local frames
        (frame_a, frame_b) and the fraction t in [0, 1) to lerp between them; frame_b is the
        cycle's successor of frame_a (after end - 1 comes start)."""
        i = self.index(member)
        start, end = self.cycles[i]
        p = self.phases[i]
        L = end - start
        u = float(phi) % 1.0
        if u < p[0]:
            u += 1.0
        j = int(np.searchsorted(p, u, side="right")) - 1  # p[j] <= u, j in [0, L - 1]
        j = min(max(j, 0), L - 1)
        nxt = p[j + 1] if j + 1 < L else p[0] + 1.0
        t = (u - p[j]) / (nxt - p[j])
        t = min(max(t, 0.0), math.nextafter(1.0, 0.0))
        return start + j, start + (j + 1) % L, float(t)

    def phase_at(self, member: str, frame: int) -> float:
        """Phase in [0, 1) of the local `frame` of `member` (a frame outside the cycle
        counts from the cycle's start, modulo its length: where the loop would show it)."""
        i = self.index(member)
        start, end = self.cycles[i]
        return float(self.phases[i][(int(frame) - start) % (end - start)] % 1.0)

    def weights_for_speed(self, speed: float) -> tuple[np.ndarray, bool]:
        """Member weights `(k,)` (sum 1) whose speeds mix to `speed`: the two members that
        bracket it, linearly; and whether `speed` was outside the family's range (clamped
        to the slowest or fastest member)."""
        s = np.asarray(self.speeds)
        lo, hi = float(s[0]), float(s[-1])
        clamped = not lo <= speed <= hi
        v = min(max(float(speed), lo), hi)
        w = np.zeros(len(s))
        j = int(np.searchsorted(s, v, side="right")) - 1
        if j >= len(s) - 1:
            w[-1] = 1.0
        else:
            a = (v - s[j]) / (s[j + 1] - s[j]) if s[j + 1] > s[j] else 0.0
            w[j], w[j + 1] = 1.0 - a, a
        return w, clamped


# ---------------------------------------------------------------------------------------------
# graph.json + graph.npz


class FamilyMemberRecord(TypedDict):
    """One member of a graph.json family record: its loop cycle [start, end) in frames, its
    speed (units/s) and turn rate (deg/s)."""

    motion: str
    cycle: list[int]
    speed: float
    turn: float


class FamilyRecord(TypedDict):
    """One graph.json `families` entry, as graph_file's SCHEMA checks it on open."""

    name: str
    reference: str
    declared: bool
    match_cost: float
    members: list[FamilyMemberRecord]


def families_to_json(families: Sequence[Family]) -> tuple[list[FamilyRecord], np.ndarray]:
    """The graph.json `families` records and the graph.npz `family_phase` array `(P,)`
    float64 (every member's phases, family by family, member by member)."""
    docs: list[FamilyRecord] = []
    parts: list[np.ndarray] = []
    for f in families:
        docs.append({
            "name": f.name, "reference": f.reference, "declared": f.declared,
            "match_cost": f.match_cost,
            "members": [{"motion": m, "cycle": list(c), "speed": s, "turn": t}
                        for m, c, s, t in zip(f.members, f.cycles, f.speeds, f.turns,
                                              strict=True)],
        })
        parts.extend(f.phases)
    phase = np.concatenate(parts) if parts else np.zeros(0)
    return docs, phase.astype(np.float64)


def families_from_json(docs: Sequence[Mapping[str, Any]], phase: np.ndarray,
                       frames: Mapping[str, int], where: str) -> list[Family]:
    """The families of a graph file, checked against its motions and frame counts (`frames`)
    and the `(P,)` `phase` array; anything inconsistent is a FormatError naming `where`."""

    def bad(what: str) -> FormatError:
        return FormatError(f"{where}: malformed families: {what}")

    if phase.ndim != 1 or phase.dtype.kind != "f":
        raise bad(f"family_phase has shape {phase.shape} and dtype {phase.dtype}, expected "
                  "(P,) floats")
    out: list[Family] = []
    o = 0
    seen: set[str] = set()
    for d in docs:
        name, ms = d["name"], d["members"]
        if name in seen:
            raise bad(f"family {name!r} twice")
        seen.add(name)
        if len(ms) < 2:
            raise bad(f"family {name!r} has fewer than two members")
        members = [m["motion"] for m in ms]
        if len(set(members)) != len(members):
            raise bad(f"family {name!r} lists a motion twice")
        if d["reference"] not in members:
            raise bad(f"family {name!r}: reference {d['reference']!r} is not a member")
        cycles, phases = [], []
        for m in ms:
            mo = m["motion"]
            if mo not in frames:
                raise bad(f"family {name!r}: no motion {mo!r} in the graph")
            s, e = int(m["cycle"][0]), int(m["cycle"][1])
            if not 0 <= s < e - 1 < frames[mo]:
                raise bad(f"family {name!r}: cycle [{s}, {e}) of {mo!r} is outside its "
                          f"{frames[mo]} frames")
            p = phase[o : o + e - s]
            o += e - s
            if (len(p) != e - s or not np.isfinite(p).all() or not 0 <= p[0] < 1
                    or (np.diff(p) <= 0).any() or p[-1] >= p[0] + 1):
                raise bad(f"family {name!r}: phases of {mo!r} are not strictly increasing "
                          "over less than one cycle from [0, 1)")
            cycles.append((s, e))
            phases.append(np.asarray(p, np.float64))
        speeds = [float(m["speed"]) for m in ms]
        if any(b < a for a, b in zip(speeds, speeds[1:], strict=False)):
            raise bad(f"family {name!r}: members are not sorted by speed")
        out.append(Family(name, tuple(members), d["reference"], tuple(cycles), tuple(phases),
                          tuple(speeds), tuple(float(m["turn"]) for m in ms),
                          bool(d.get("declared", False)), float(d.get("match_cost", 0.0))))
    if o != len(phase):
        raise bad(f"family_phase holds {len(phase)} values, the cycles {o}")
    return out
