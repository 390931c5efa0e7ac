"""Steering inside a motion family (docs/steering.md): the state machine that blends a family's
time-aligned members with weights chosen for a requested speed, one captured-rate key at a
time, so that synth/player.py only decides when to enter and leave it.

Per key: the weights move towards their target at a bounded rate (`WEIGHT_SECONDS` for the
full range: no pop), the shared phase advances by one blended frame, every member with weight
contributes its two captured frames at that phase (`Family.frame_at`), and the root moves by
the members' captured velocities, each scaled by the rate its member is played at, so one
blended cycle covers the blended stride (planted feet stay put).

Turning members (|turn| >= TURN_MEMBER_DEG_S) are blended over (speed, turn rate): their
frames and velocities are turned back by the heading they have reached (`member_yaw`), so all
members face alike, and the yaw they advance is reported (`FamilyKey.turn`) for the Player's
world yaw; `parametric_weights` picks the weights for a requested (speed, turn rate)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from dynsurf.graph.families import TURN_MEMBER_DEG_S, Family, member_yaw
from dynsurf.synth.root_motion import to_ground, yaw_matrix

__all__ = ["SPEED_SLACK", "TURN_DEADBAND_DEG_S", "TURN_MEMBER_DEG_S", "WEIGHT_SECONDS",
           "FamilyKey", "FamilySteer", "blend_speed", "move_weights", "parametric_weights",
           "speed_weights"]

#: the member weights cross their full range (one-hot to one-hot) in at least this long
WEIGHT_SECONDS = 0.5
#: turn-rate requests below this (deg / s, either way) blend no turning member: going straight
#: the turning members' weights are exactly 0 (the request's magnitude is reduced by it, so
#: the weights still grow continuously from 0)
TURN_DEADBAND_DEG_S = 2.0
#: a turning member may take weight although its speed differs from the request's by up to
#: this fraction of the request (the sample's walk_left is 0.5 % faster than the walk)
SPEED_SLACK = 0.02


def speed_weights(speeds: np.ndarray, lengths: np.ndarray, speed: float
                  ) -> tuple[np.ndarray, int]:
    """Member weights `(k,)` (sum 1) whose blend travels at `speed`, and -1 / 0 / +1 for a
    request below / inside / above the range (then clamped). `speeds` `(k,)` increasing
    (units/s), `lengths` `(k,)` cycle lengths (frames). The two bracketing members i, i+1 get
    (1 - a, a) with a = L_i (s - s_i) / (L_i (s - s_i) + L_{i+1} (s_{i+1} - s)), which makes
    `blend_speed` exactly s."""
    s = np.asarray(speeds, np.float64)
    L = np.asarray(lengths, np.float64)
    side = -1 if speed < s[0] else (1 if speed > s[-1] else 0)
    v = min(max(float(speed), float(s[0])), float(s[-1]))
    w = np.zeros(len(s))
    j = int(np.searchsorted(s, v, side="right")) - 1
    if j >= len(s) - 1:
        w[-1] = 1.0
        return w, side
    lo, hi = L[j] * (v - s[j]), L[j + 1] * (s[j + 1] - v)
    a = lo / (lo + hi) if lo + hi > 0 else 0.0
    w[j], w[j + 1] = 1.0 - a, a
    return w, side


def parametric_weights(speeds: np.ndarray, turns: np.ndarray, lengths: np.ndarray,
                       speed: float, turn: float) -> tuple[np.ndarray, int]:
    """Member weights `(k,)` (sum 1) for a requested `speed` (units/s) and turn rate `turn`
    (deg/s, counter-clockwise +), and the speed's side of the straight members' range (as
    `speed_weights`). `speeds`, `turns`, `lengths` `(k,)`: the members' parameters, sorted by
    speed. A 2-D parametric blend (Casas et al. 2012): the turning member c on the request's
    side whose speed is nearest gets the share u_c = min(1, r / turn_c) of the cycle time (r
    the request less `TURN_DEADBAND_DEG_S`), capped so that the straight members can make up
    the speed within `SPEED_SLACK`; the straight members bracketing the remaining speed
    v' = (v - u_c s_c) / (1 - u_c) share the rest linearly, u; weights are u / L normalised,
    so the blend's mean speed is v and its mean turn rate r wherever the members reach them.
    Without turning members on that side, or inside the dead band, this is `speed_weights`
    over the straight members (turning weights 0)."""
    s = np.asarray(speeds, np.float64)
    tr = np.asarray(turns, np.float64)
    L = np.asarray(lengths, np.float64)
    straight = np.nonzero(np.abs(tr) < TURN_MEMBER_DEG_S)[0]
    ws, side = speed_weights(s[straight], L[straight], speed)
    w = np.zeros(len(s))
    w[straight] = ws
    r = math.copysign(max(0.0, abs(float(turn)) - TURN_DEADBAND_DEG_S), float(turn))
    cand = [i for i in range(len(s)) if abs(tr[i]) >= TURN_MEMBER_DEG_S and tr[i] * r > 0]
    if r == 0.0 or not cand:
        return w, side
    ss = s[straight]
    lo, hi = float(ss[0]), float(ss[-1])
    v = min(max(float(speed), lo), hi)
    c = min(cand, key=lambda i: (abs(float(s[i]) - v), i))
    sc = float(s[c])
    uc = min(1.0, r / float(tr[c]))
    tol = SPEED_SLACK * v
    if sc > lo:
        uc = min(uc, (v - lo + tol) / (sc - lo))
    if sc < hi:
        uc = min(uc, (hi - v + tol) / (hi - sc))
    u = np.zeros(len(s))
    u[c] = uc
    if uc < 1.0:
        rest = min(max((v - uc * sc) / (1.0 - uc), lo), hi)
        j = int(np.searchsorted(ss, rest, side="right")) - 1
        if len(ss) == 1 or j >= len(ss) - 1:
            u[straight[-1]] += 1.0 - uc
        else:
            a = (rest - ss[j]) / (ss[j + 1] - ss[j])
            u[straight[j]] += (1.0 - uc) * (1.0 - a)
            u[straight[j + 1]] += (1.0 - uc) * a
    w = u / L
    return w / w.sum(), side


def blend_speed(speeds: np.ndarray, lengths: np.ndarray, weights: np.ndarray) -> float:
    """Mean root speed (units/s) of the blend at `weights` `(k,)`: sum w_m s_m L_m / sum w_m L_m
    (each member played at L_m / L_w of its rate)."""
    w = np.asarray(weights, np.float64)
    L = np.asarray(lengths, np.float64)
    return float((w * np.asarray(speeds) * L).sum() / (w * L).sum())


def move_weights(w: np.ndarray, target: np.ndarray, rate: float) -> np.ndarray:
    """`w` `(k,)` moved towards `target` `(k,)` along the straight line, no component by more
    than `rate`: stays a convex combination when both are."""
    d = np.asarray(target, np.float64) - w
    big = float(np.abs(d).max()) if len(d) else 0.0
    if big <= rate:
        return np.asarray(target, np.float64).copy()
    return w + d * (rate / big)


@dataclass
class FamilyKey:
    """What one family key shows and how the root moves with it."""

    mix: tuple[tuple[int, float], ...]  # (global node, weight) pairs, weights summing to one
    velocity: np.ndarray  # (3,) captured-frame root displacement for this key
    height: float  # root height (up coordinate)
    member: str  # the member with the largest weight
    node: int  # that member's frame a (global node)
    yaws: tuple[float, ...] = ()  # per mix entry, radians to turn its decoded frame by
    turn: float = 0.0  # yaw (radians) the turning members advanced in this key, weighted


class FamilySteer:
    """Blending state of one family (docs/steering.md "Runtime state inside a family")."""

    def __init__(self, family: Family, offsets: Mapping[str, int], velocities: np.ndarray,
                 heights: np.ndarray, headings: Mapping[str, float], fps: float,
                 up_axis: str = "y"):
        self.family = family
        self.fps = float(fps)
        self.up_axis = up_axis
        self._off = np.array([int(offsets[m]) for m in family.members], np.int64)
        self._vel = velocities  # (N, 3) per-node captured velocity (the Player's)
        self._height = heights  # (N,)
        self._theta = np.array([float(headings[m]) for m in family.members])  # (k,) radians
        self.lengths = np.array([e - s for s, e in family.cycles], np.float64)  # (k,)
        self.speeds = np.asarray(family.speeds, np.float64)  # (k,)
        self.turns = np.asarray(family.turns, np.float64)  # (k,) deg / s
        self.turning = np.abs(self.turns) >= TURN_MEMBER_DEG_S  # (k,) bool
        #: the slowest member that does not turn: where stop() and a leave without a member
        #: settle
        self.slowest = int(np.nonzero(~self.turning)[0][0]) if (~self.turning).any() else 0
        self.rate = 1.0 / (WEIGHT_SECONDS * float(fps))
        k = len(family.members)
        self.phi = 0.0
        self.w = np.zeros(k)
        self.target = np.zeros(k)
        self.speed_req = 0.0
        self.turn_req = 0.0
        for i in np.nonzero(self.turning)[0]:
            self._theta[i] = self._turned_heading(int(i))

    def yaw_at(self, index: int, frame: float) -> float:
        """Heading (radians) member `index` has reached at local `frame` (`member_yaw`)."""
        return member_yaw(float(self.turns[index]), frame, self.family.cycles[index][0],
                          self.fps)

    def _turned_heading(self, index: int) -> float:
        """Travel heading (capture coordinates, radians) of a turning member's cycle with its
        velocities turned back as the key turns them: the direction it travels in when
        blended."""
        s, e = self.family.cycles[index]
        d = np.zeros(3)
        for f in range(s, e):
            d += yaw_matrix(-self.yaw_at(index, f), self.up_axis) @ self._vel[self._off[index] + f]
        g = to_ground(d, self.up_axis)
        return math.atan2(float(g[1]), float(g[0]))

    def copy(self) -> FamilySteer:
        out = FamilySteer.__new__(FamilySteer)
        out.__dict__.update(self.__dict__)
        out.w, out.target = self.w.copy(), self.target.copy()
        return out

    def in_cycle(self, member: str, frame: int) -> bool:
        """Whether local `frame` of `member` lies in its loop cycle (where the state can start)."""
        s, e = self.family.cycle(member)
        return s <= int(frame) < e

    def start(self, member: str, frame: int) -> float:
        """Begin at `member`'s local `frame`: its phase, all weight on it. Returns the heading
        (radians) the member has reached there, by which the world yaw must turn so that the
        turned-back frame shows as before (0 for a straight member)."""
        i = self.family.index(member)
        self.phi = self.family.phase_at(member, frame)
        self.w = np.zeros(len(self.w))
        self.w[i] = 1.0
        self.target = self.w.copy()
        s, e = self.family.cycles[i]
        return self.yaw_at(i, s + (int(frame) - s) % (e - s))

    def set_speed(self, speed: float) -> int:
        """Target weights for `speed` (and the last turn rate); -1 / 0 / +1: below / inside /
        above the range."""
        self.speed_req = float(speed)
        if not self.turning.any():
            self.target, side = speed_weights(self.speeds, self.lengths, speed)
            return side
        self.target, side = parametric_weights(self.speeds, self.turns, self.lengths,
                                               self.speed_req, self.turn_req)
        return side

    def set_turn(self, turn: float) -> None:
        """Target weights for the last speed and turn rate `turn` (deg/s, counter-clockwise
        +): what the Player's heading controller asks for each key. No-op without turning
        members."""
        if self.turning.any():
            self.turn_req = float(turn)
            self.target, _ = parametric_weights(self.speeds, self.turns, self.lengths,
                                                self.speed_req, self.turn_req)

    def set_member(self, index: int) -> None:
        """Target all weight on member `index` (leaving, stopping)."""
        self.target = np.zeros(len(self.w))
        self.target[index] = 1.0

    @property
    def dominant(self) -> int:
        return int(np.argmax(self.w))

    @property
    def dominant_straight(self) -> int:
        """The member that does not turn with the largest weight (the slowest if none has)."""
        w = np.where(self.turning, -1.0, self.w)
        return int(np.argmax(w)) if float(w.max()) > 0 else self.slowest

    def exit_yaw(self) -> float:
        """Heading (radians) the dominant member has reached at its frame a: what the world
        yaw gives back when the Player leaves the family on it (0 for a straight member)."""
        d = self.dominant
        return self.yaw_at(d, self.family.frame_at(self.family.members[d], self.phi)[0])

    def settled_on(self, index: int) -> bool:
        """All weight on member `index`."""
        return bool(self.w[index] >= 1.0 - 1e-12)

    def theta(self) -> float:
        """Travel heading of the blend in capture coordinates (radians): the members' headings'
        circular mean weighted by `w`."""
        return math.atan2(float((self.w * np.sin(self._theta)).sum()),
                          float((self.w * np.cos(self._theta)).sum()))

    def frames(self) -> list[tuple[int, int, int, float, float]]:
        """(member index, frame a, frame b, t, frames per unit phase there) of every member
        with weight, at the phase."""
        out = []
        for i, m in enumerate(self.family.members):
            if self.w[i] > 0:
                a, b, t = self.family.frame_at(m, self.phi)
                p = self.family.phases[i]
                j = a - self.family.cycles[i][0]
                gap = p[j + 1] - p[j] if j + 1 < len(p) else p[0] + 1.0 - p[-1]
                out.append((i, a, b, t, 1.0 / float(gap)))
        return out

    def key(self) -> FamilyKey:
        """Advance one captured-rate key (docs/steering.md steps 1-5)."""
        self.w = move_weights(self.w, self.target, self.rate)
        # the phase step that advances the members' frames by one on (weighted) average:
        # a member alone plays at its captured rate, a blend at the rate its weights give
        here = self.frames()
        dphi = 1.0 / sum(float(self.w[i]) * rate for i, _, _, _, rate in here)
        before = {i: a + t for i, a, _, t, _ in here}
        self.phi = (self.phi + dphi) % 1.0
        mix: list[tuple[int, float]] = []
        yaws: list[float] = []
        vel = np.zeros(3)
        turn = 0.0
        for i, a, b, t, _ in self.frames():
            wi = float(self.w[i])
            na, nb = int(self._off[i] + a), int(self._off[i] + b)
            mix.append((na, wi * (1.0 - t)))
            ya, yb = -self.yaw_at(i, a), -self.yaw_at(i, b)
            yaws.append(ya)
            if t > 0:
                mix.append((nb, wi * t))
                yaws.append(yb)
            # member i's captured displacement over the frames it actually advanced
            adv = (a + t - before[i]) % self.lengths[i]
            if self.turning[i]:
                va = yaw_matrix(ya, self.up_axis) @ self._vel[na]
                vb = yaw_matrix(yb, self.up_axis) @ self._vel[nb]
                vel += wi * adv * ((1.0 - t) * va + t * vb)
                turn += wi * adv * math.radians(float(self.turns[i])) / self.fps
            else:
                vel += wi * adv * ((1.0 - t) * self._vel[na] + t * self._vel[nb])
        height = float(sum(w * self._height[n] for n, w in mix))
        d = self.dominant
        a = self.family.frame_at(self.family.members[d], self.phi)[0]
        return FamilyKey(tuple(mix), vel, height, self.family.members[d], int(self._off[d] + a),
                         tuple(yaws), turn)
