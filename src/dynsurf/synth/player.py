"""The Player (paper Sec 4.6): a real-time state machine that turns a Character bundle into a
continuous stream of world-space meshes.

Internally it runs at the character's capture rate, producing one *key* per captured frame
step: a latent code, the root velocity and height that go with it, and its labels (motion,
play/blend, weight). With no request the current motion plays on through its loop edge
forever; a request routes through the graph's next-hop table (`next_edge`) and plays the
transition's blend frames (`blend.py`). Output frames at any rate (e.g. 60 fps from 30 fps
data) interpolate between consecutive keys: root placement linearly, the shape through the
codec's blend operator `decode_mix` over the (at most four) captured frames the two keys mix
(bones mixed on SO(3) for the skinning codec, `codec/bone_blend.py`).

Latency: a request is obeyed by the very next key generated, i.e. within one captured frame;
at the capture rate the next `step()` already moves towards the target."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from dynsurf.contracts import PlayableCharacter
from dynsurf.errors import DynsurfError, InputError, InvalidValueError
from dynsurf.graph.edges import Edge, EdgeKind
from dynsurf.graph.families import Family
from dynsurf.synth.blend import BlendPlan, plan_edge
from dynsurf.synth.path_follow import PathAction, PathFollower, Polyline
from dynsurf.synth.root_motion import (
    RootState,
    fit_yaw,
    root_velocities,
    to_ground,
    travel_heading,
    up_index,
    wrap_angle,
    yaw_matrix,
)
from dynsurf.synth.steer import FamilySteer
from dynsurf.values import OUTPUT_FPS

#: steering: fraction of the heading error corrected per captured frame, and max turn rate
_STEER_GAIN = 0.15
_MAX_TURN_RAD_PER_S = math.radians(120.0)
#: a transition's rigid yaw fit is applied only if the rotated mismatch is below this fraction
HEADING_EXPLAINED = 0.5
#: highest output frame rate a Player accepts (`values.OUTPUT_FPS`: 240, the fastest
#: displays; 60 already upsamples 30 fps data). The capture rate itself is always accepted
MAX_FPS = OUTPUT_FPS.hi
#: a motion "travels" (can follow a path) above this speed, in character sizes per second
_MIN_TRAVEL = 0.05


@dataclass
class PlayerFrame:
    """One output frame."""

    vertices: np.ndarray  # (N, 3) float32 world coordinates, root motion applied
    motion: str  # current motion (the target while blending)
    state: str  # "play" | "blend"
    blend_weight: float  # 0 while playing; a_t in (0, 1] while blending
    source_motion: str
    target_motion: str
    node: int  # graph node (global frame); while blending, the target frame g_t
    time: float  # seconds since the start (output clock)
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))  # root, world
    yaw: float = 0.0  # world heading offset about the up axis (radians)
    edge_kind: str = "step"  # edge that produced this frame: step | loop | transition
    source_node: int = -1  # while blending, the source frame s_t mixed in; else = node
    #: (d,) float32 linear mix sum_i w_i z[mix_nodes[i]] of the captured latents; `vertices`
    #: are `codec.decode_mix(z[mix_nodes], mix_weights)`, which equals decode(latent) only
    #: for a codec whose blend is linear in the latent (PCA), not for the skin's bone blend
    latent: np.ndarray | None = None
    #: (M,) captured frames (global nodes, M <= 4) and (M,) weights summing to one that this
    #: frame mixes: one node while playing at the capture rate, source and target frames while
    #: blending, those of two consecutive keys between keys
    mix_nodes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    mix_weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: the motion family being steered (docs/steering.md), "" outside one
    family: str = ""
    #: (M,) radians each mixed frame is turned by about the up axis before it is mixed (a
    #: turning family member's frames, turned back to face as the others; empty: all 0):
    #: `vertices` mix `decode_mix` of each group of equal yaw, turned by it
    mix_yaws: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass
class _Key:
    """One captured-rate frame of the synthesised stream, already placed in the world."""

    z: np.ndarray
    node: int
    state: str
    weight: float
    source_motion: str
    target_motion: str
    position: np.ndarray
    yaw: float
    edge_kind: str
    source_node: int
    mix: tuple[tuple[int, float], ...]  # (captured node, weight) pairs whose blend this is
    family: str = ""
    yaws: tuple[float, ...] = ()  # per mix entry, radians its frame is turned by (() = all 0)


@dataclass
class _BlendFrame:
    z: np.ndarray
    velocity: np.ndarray
    height: float
    dyaw: float
    source: int
    target: int
    weight: float
    kind: str
    mix: tuple[tuple[int, float], ...]


class Player:
    """Real-time synthesis from a Character (see docs/architecture.md for the contract)."""

    def __init__(self, character: PlayableCharacter, fps: float | None = None,
                 motion: str | None = None, heading_correction: bool = True):
        self.character = character
        self.graph = character.graph
        # the capture rate was checked where the character was loaded (values.CAPTURE_FPS);
        # another rate is an output rate: 0 is not "the default", NaN would make the clock
        # never advance, 1e9 a script of a billion frames
        self.source_fps = float(character.fps)
        self.fps = (self.source_fps if fps is None or fps == self.source_fps
                    else OUTPUT_FPS.check(fps, "player fps"))
        self.up_axis = character.up_axis
        self._up = up_index(self.up_axis)
        self.heading_correction = heading_correction
        self._motions = list(character.motions)
        self._offsets = dict(character.frame_offsets())
        self._z = character.all_latents().astype(np.float32)
        roots = character.all_roots().astype(np.float64)
        # per-node velocity inside its own motion (no velocity across motion boundaries)
        self._vel = np.concatenate(
            [root_velocities(character.roots[m]) for m in self._motions], axis=0
        )
        self._height = roots[:, self._up].copy()
        self._heading = {m: travel_heading(character.roots[m], self.up_axis) for m in self._motions}
        # horizontal distance each clip's root covers (its path length on the ground)
        self._travel = {
            m: float(np.linalg.norm(np.diff(to_ground(character.roots[m], self.up_axis), axis=0),
                                    axis=1).sum())
            for m in self._motions
        }
        # size of the character (height range of the roots + half its decoded extent), the
        # yardstick for "does this motion travel" and path look-ahead
        self._size = float(np.ptp(self._height)) + float(
            np.abs(character.codec.decode(self._z[0])).max())
        self._yaw_cache: dict[tuple[int, int], float] = {}
        self._stay = self._stay_edges()
        #: motion families of the graph (graph/families.py); steering blends their members
        self._families: list[Family] = list(getattr(self.graph, "families", None) or [])
        self._rest: str | None | bool = False  # the rest motion, computed on first stop()
        self._initial_motion = motion or self._motions[0]
        self._check_motion(self._initial_motion)
        self.reset()

    # ------------------------------------------------------------------ public API
    @property
    def motions(self) -> list[str]:
        return list(self._motions)

    @property
    def node(self) -> int:
        """Graph node of the newest key (where routing continues from)."""
        return int(self._node)

    def speed(self, motion: str) -> float:
        """Mean horizontal root speed of a motion, units per second."""
        return self._travel[motion] / max(1, self.character.frames(motion) - 1) * self.source_fps

    def path_seconds(self) -> float | None:
        """Expected time to cover the path being followed at its motion's speed."""
        if self._follower is None:
            return None
        m = self._follow_motion or self.current_motion
        return self._follower.path.length / max(self.speed(m), 1e-9)

    @property
    def current_motion(self) -> str:
        return self._motion_of(self._node)

    @property
    def requested_motion(self) -> str | None:
        return self._target

    @property
    def position(self) -> np.ndarray:
        """The character's root position in the world, `(3,)` float64 (a copy)."""
        return self._root.position.copy()

    @property
    def path_done(self) -> bool:
        return self._follower is not None and self._follower.done

    @property
    def following(self) -> bool:
        return self._follower is not None and not self._follower.done

    def reset(self, motion: str | None = None) -> None:
        """Back to the first frame of `motion` (default: the initial one) at the origin."""
        motion = motion or self._initial_motion
        self._check_motion(motion)
        self._node = self._offsets[motion]
        self._root = RootState(self.up_axis)
        self._root.position[self._up] = self._height[self._node]
        self._queue: deque[_BlendFrame] = deque()
        self._target: str | None = None
        self._target_node: int | None = None
        self._in_motion = 0
        self._follower: PathFollower | None = None
        self._follow_motion: str | None = None
        self._action_motion: str | None = None
        self._frame_index = 0
        self._prev = self._make_key(self._z[self._node], self._node, "play", 0.0, motion,
                                    motion, "step")
        self._next: _Key | None = None
        self._key_time = 0  # index of self._prev on the captured clock
        self._snapshot: tuple | None = None
        self.transitions_taken = 0
        # steering (docs/steering.md): the family state while inside one, the request
        # (speed units/s, world heading radians), the family it targets, leaving / stopping
        self._fam: FamilySteer | None = None
        self._steer_req: tuple[float, float] | None = None
        self._steer_family: Family | None = None
        self._exit = False
        self._stopping = False
        #: what a steer request could not do (a speed outside the family's range), each once
        self.steer_notes: list[str] = []

    def request(self, motion: str) -> None:
        """Go to `motion` through the cheapest transition; it then loops there."""
        self._check_motion(motion)
        self._rewind_lookahead()
        self._end_steer(motion)
        self._target_node = None
        self._target = None if motion == self.current_motion and not self._queue else motion

    def request_frame(self, node: int) -> None:
        """Go to a given graph node: route into its motion, then play on until reaching it."""
        # a whole number (int or numpy integer): 1.7 must not become node 1, nor True node 1
        if isinstance(node, bool) or not isinstance(node, (int, np.integer)):
            raise InputError(f"node must be a whole number, got {node!r}")
        if not 0 <= int(node) < self.graph.num_nodes:
            raise InputError(f"node {node} is not in the graph (0 .. {self.graph.num_nodes - 1})")
        self._rewind_lookahead()
        self._end_steer(self._motion_of(int(node)))
        self._target_node = int(node)
        self._target = self._motion_of(int(node))

    def follow(self, points_xy: np.ndarray, actions: Sequence[tuple[float, str]] = (),
               motion: str | None = None, lookahead: float | None = None) -> None:
        """Travel along a ground polyline (K, 2) in `motion` (default: the current one),
        steering towards the path; each (fraction, motion) action is requested once the
        character has covered that fraction of the path, then it resumes `motion`."""
        motion = motion or self.current_motion
        self._check_motion(motion)
        if not self._travels(motion):
            raise InputError(
                f"motion {motion!r} does not travel, so it cannot follow a path "
                f"(travelling motions: {', '.join(self.travelling_motions()) or 'none'})"
            )
        acts = []
        for frac, act in actions:
            self._check_motion(act)
            if not 0.0 <= float(frac) <= 1.0:
                raise InputError(f"path action fraction must be in [0, 1], got {frac}")
            acts.append(PathAction(float(frac), act))
        speed = self.speed(motion)  # units per second
        path = Polyline(points_xy)
        la = lookahead if lookahead is not None else max(0.6 * speed, 0.3 * self._size)
        self._end_steer(motion)
        self._follower = PathFollower(path, lookahead=la, end_tolerance=max(speed / 3, 0.5 * la),
                                      actions=sorted(acts, key=lambda a: a.fraction))
        self._follow_motion = motion
        if self.current_motion != motion:
            self.request(motion)

    # ------------------------------------------------------------------ steering
    @property
    def families(self) -> list[Family]:
        """The graph's motion families (what `steer` blends)."""
        return list(self._families)

    @property
    def steering(self) -> bool:
        """Whether the newest key comes from a family blend (docs/steering.md)."""
        return self._fam is not None

    @property
    def heading(self) -> float:
        """The character's travel heading in the world, degrees counter-clockwise seen from
        above (0: the ground axis h1): world yaw + the travel direction of what plays (the
        blend's inside a family; for a motion that does not travel, the direction the family
        reference would take)."""
        if self._fam is not None:
            theta = self._fam.theta()
        else:
            m = self.current_motion
            t = self._heading[m] if self._travels(m) else None
            if t is None and self._families:
                t = self._heading[self._families[0].reference]
            theta = t or 0.0
        return math.degrees(wrap_angle(self._root.yaw + theta))

    def steer(self, speed: float, heading: float) -> None:
        """Travel at `speed` (units/s) towards world `heading` (degrees, counter-clockwise
        seen from above, as `heading`): blends a motion family's members for the speed,
        reached through the graph from any motion (docs/steering.md). Speed 0 is `stop()`; a
        speed outside the family's range is clamped (noted once in `steer_notes`)."""
        speed, heading = float(speed), float(heading)
        if not (math.isfinite(speed) and math.isfinite(heading)) or speed < 0:
            raise InvalidValueError(f"steer needs a finite speed >= 0 and a finite heading, "
                                    f"got speed {speed}, heading {heading}")
        if not self._families:
            raise InputError("this character's graph has no motion family, so it cannot be "
                             "steered (families: docs/graph.md; declare one with `dynsurf "
                             "graph ... --family NAME=motion1,motion2`)")
        self._rewind_lookahead()
        self._follower = None
        self._follow_motion = self._action_motion = None
        if speed == 0:
            self._stop_now()
            return
        self._steer_req = (speed, math.radians(heading))
        self._stopping = False
        self._exit = False
        if self._fam is not None:
            self._target = self._target_node = None  # a request still leaving is dropped
            self._note_range(self._fam.family, self._fam.set_speed(speed))
            return
        fam = min(self._families, key=lambda f: _range_distance(f, speed))
        self._steer_family = fam
        lo, hi = fam.speed_range
        self._note_range(fam, -1 if speed < lo else (1 if speed > hi else 0))
        if self.current_motion not in fam.members:
            nearest = min(fam.straight or fam.members, key=lambda m: abs(fam.speed(m) - speed))
            self._target_node = None
            self._target = nearest

    def stop(self) -> None:
        """Stand still: the family's weights go to its slowest member, then the Player goes
        to the rest motion (the looping motion outside the families that travels least), if
        the graph has one (docs/steering.md "Stop")."""
        self._rewind_lookahead()
        self._follower = None
        self._follow_motion = self._action_motion = None
        self._stop_now()

    def _stop_now(self) -> None:
        if self._fam is not None:
            self._stopping = True
            self._exit = False
            self._target = self._target_node = None
            self._fam.set_member(self._fam.slowest)
            return
        self._steer_req = None
        rest = self.rest_motion()
        if rest is not None and self._travels(self.current_motion):
            self._target_node = None
            self._target = rest

    def rest_motion(self) -> str | None:
        """The motion `stop()` ends in: among the motions outside every family that do not
        travel and whose default playback loops inside them, the one that moves least
        (`_stillness`); None if none (then `stop()` stays at the slowest member)."""
        if self._rest is False:
            inside = {m for f in self._families for m in f.members}
            loops = [m for m in self._motions
                     if m not in inside and not self._travels(m) and self._loops(m)]
            self._rest = min(loops, key=lambda m: (self._stillness(m), m)) if loops else None
        return self._rest if isinstance(self._rest, str) else None

    def _stillness(self, motion: str) -> float:
        """How much `motion` moves, units/s: its root's horizontal speed plus the mean speed
        of its centred vertices (decoded at up to 16 frames): standing still scores lowest,
        a jump in place or a dance higher."""
        first, n = self._offsets[motion], self.character.frames(motion)
        idx = np.unique(np.linspace(0, n - 1, min(n, 16)).round().astype(np.int64))
        if len(idx) < 2:
            return self.speed(motion)
        v = self.character.codec.decode(self._z[first + idx]).astype(np.float64)
        step = np.linalg.norm(np.diff(v, axis=0), axis=2).mean(axis=1)  # (len - 1,)
        body = float((step / (np.diff(idx) / self.source_fps)).mean())
        return self.speed(motion) + body

    def _loops(self, motion: str) -> bool:
        """Whether playing `motion` with no request stays in it for ever (its default edges
        and stay edges never leave it)."""
        n = self._offsets[motion]
        for _ in range(3 * self.character.frames(motion) + 2):
            e = self._stay.get(n) or self.graph.next_frame(n)
            n = int(e.dst)
            if self._motion_of(n) != motion:
                return False
        return True

    def _note_range(self, fam: Family, side: int) -> None:
        """Say once per family and side that a requested speed was clamped to its range."""
        if side == 0:
            return
        lo, hi = fam.speed_range
        msg = (f"steer: speed clamped to family {fam.name!r}'s range {lo:.3g} .. {hi:.3g} "
               f"units/s ({'below' if side < 0 else 'above'} it)")
        if msg not in self.steer_notes:
            self.steer_notes.append(msg)

    def _end_steer(self, motion: str | None = None) -> None:
        """A motion request ends steering: inside a family the weights go one-hot (on `motion`
        if it is a member, else on the heaviest member) before the graph takes over."""
        self._steer_req = None
        self._stopping = False
        if self._fam is not None:
            fam = self._fam.family
            self._exit = True
            self._fam.set_member(fam.index(motion) if motion in fam.members
                                 else self._fam.dominant_straight)

    def _enter_family(self) -> bool:
        """Start the family state if the newest key plays a member inside its cycle."""
        fam, req = self._steer_family, self._steer_req
        if fam is None or req is None or self._queue:
            return False
        m = self.current_motion
        if m not in fam.members:
            return False
        fs = FamilySteer(fam, self._offsets, self._vel, self._height, self._heading_of,
                         self.source_fps, self.up_axis)
        local = self._node - self._offsets[m]
        if not fs.in_cycle(m, local):
            return False
        # a turning member's frames are turned back inside the family: the world yaw takes
        # over the heading it had reached (0 for a straight member)
        self._root.turn(fs.start(m, local))
        self._note_range(fam, fs.set_speed(req[0]))
        self._fam = fs
        self._target = self._target_node = None
        return True

    @property
    def _heading_of(self) -> dict[str, float]:
        return {m: (h if h is not None else 0.0) for m, h in self._heading.items()}

    def _family_key(self) -> _Key | None:
        """The next key from the family state, or None once it has handed over to the graph
        (left for a request, or stopped at the slowest member with a rest motion)."""
        fs = self._fam
        assert fs is not None
        if self._exit and fs.settled_on(int(np.argmax(fs.target))):
            self._root.turn(-fs.exit_yaw())  # the member plays on in capture coordinates
            self._fam, self._exit, self._in_motion = None, False, 0
            return None
        if self._stopping and fs.settled_on(fs.slowest):
            rest = self.rest_motion()
            if rest is not None:
                self._fam, self._stopping, self._in_motion = None, False, 0
                self._target, self._target_node, self._steer_req = rest, None, None
                return None
        if self._steer_req is not None:
            err = wrap_angle(self._steer_req[1] - (self._root.yaw + fs.theta()))
            limit = _MAX_TURN_RAD_PER_S / self.source_fps
            dyaw = float(np.clip(_STEER_GAIN * err, -limit, limit))
            # the turn rate asked of the family's turning members (deg/s); the yaw turns by
            # dyaw in all: what the members' blend turns plus the root path's curvature
            if not (self._stopping or self._exit):
                fs.set_turn(math.degrees(dyaw) * self.source_fps)
            self._root.turn(dyaw)
        k = fs.key()
        self._root.advance(k.velocity, k.height)
        self._node = k.node
        nodes = np.array([n for n, _ in k.mix], np.int64)
        weights = np.array([w for _, w in k.mix], np.float64)
        z = (weights[:, None] * self._z[nodes].astype(np.float64)).sum(axis=0)
        key = self._make_key(z, k.node, "play", 0.0, k.member, k.member, "step", mix=k.mix)
        key.family = fs.family.name
        key.yaws = k.yaws if any(k.yaws) else ()
        return key

    def step(self) -> PlayerFrame:
        """Advance one output frame."""
        t = self._frame_index / self.fps
        tau = self._frame_index * self.source_fps / self.fps  # captured-clock position
        self._frame_index += 1
        while tau >= self._key_time + 1 - 1e-9:
            self._advance_key()
        frac = tau - self._key_time
        a = self._prev
        if frac <= 1e-9:
            z, pos, yaw = a.z, a.position, a.yaw
            label = a
            weight = a.weight
            mix = a.mix
            yaws = a.yaws
        else:
            if self._next is None:
                self._next = self._generate_key()
            b = self._next
            z = (1.0 - frac) * a.z + frac * b.z
            mix = tuple((n, (1.0 - frac) * w) for n, w in a.mix) + tuple(
                (n, frac * w) for n, w in b.mix)
            yaws = ((a.yaws or (0.0,) * len(a.mix)) + (b.yaws or (0.0,) * len(b.mix))
                    if a.yaws or b.yaws else ())
            pos = (1.0 - frac) * a.position + frac * b.position
            yaw = a.yaw + frac * wrap_angle(b.yaw - a.yaw)
            label = a if frac < 0.5 else b
            wa = a.weight if a.state == "blend" and b.state == "blend" else 0.0
            weight = (1.0 - frac) * wa + frac * b.weight if b.state == "blend" else label.weight
            if label.state != "blend":
                weight = 0.0  # labelled by a play key: a play frame has no blend weight
        nodes = np.array([n for n, _ in mix], np.int64)
        weights = np.array([w for _, w in mix], np.float64)
        centred = self._decode_mix(nodes, weights, yaws)
        root = RootState(self.up_axis, pos, yaw)
        return PlayerFrame(
            vertices=root.place(centred),
            motion=label.target_motion if label.state == "blend" else label.source_motion,
            state=label.state,
            blend_weight=float(weight),
            source_motion=label.source_motion,
            target_motion=label.target_motion,
            node=int(label.node),
            time=float(t),
            position=np.asarray(pos, float).copy(),
            yaw=float(yaw),
            edge_kind=label.edge_kind,
            source_node=int(label.source_node),
            latent=np.array(z, np.float32),
            mix_nodes=nodes,
            mix_weights=weights,
            family=label.family,
            mix_yaws=np.array(yaws, np.float64),
        )

    def _decode_mix(self, nodes: np.ndarray, weights: np.ndarray, yaws: tuple[float, ...]
                    ) -> np.ndarray:
        """`(N, 3)` centred vertices of the mix of captured frames `nodes` `(M,)` at `weights`
        `(M,)`: the codec's `decode_mix`; with `yaws` (a turning family member's frames, turned
        back), each group of entries of equal yaw (in order of first appearance) is decoded
        with its weights renormalised, turned by its yaw, and the groups are mixed by their
        total weights."""
        if not any(yaws):
            return self.character.codec.decode_mix(self._z[nodes], weights)
        y = np.asarray(yaws, np.float64)
        out: np.ndarray | None = None
        for g in dict.fromkeys(y.tolist()):
            sel = y == g
            wg = float(weights[sel].sum())
            if wg <= 0:
                continue
            part = self.character.codec.decode_mix(self._z[nodes[sel]], weights[sel] / wg)
            part = np.asarray(part, np.float64).reshape(-1, 3)
            if g != 0.0:
                part = part @ yaw_matrix(g, self.up_axis).T
            out = wg * part if out is None else out + wg * part
        assert out is not None
        return out.astype(np.float32)

    @property
    def size(self) -> float:
        """The character's size (root height range + half its decoded extent): the yardstick
        for path look-ahead and for which motions travel."""
        return self._size

    def travel(self, motion: str) -> tuple[float | None, float]:
        """(heading angle of the motion's overall ground travel or None, its ground path
        length): what decides whether the motion can follow a path, and its speed."""
        self._check_motion(motion)
        return self._heading[motion], self._travel[motion]

    def heading_offset(self, edge: Edge) -> float:
        """Yaw (radians) the world heading turns by over loop/transition `edge`'s blend (0 for
        a step, or without heading correction); what playing the edge applies."""
        if edge.kind == "step":
            return 0.0
        return self._heading_offset(edge, plan_edge(edge))

    # ------------------------------------------------------------------ internals
    def _travels(self, motion: str) -> bool:
        """Whether a motion moves the character along the ground (can follow a path)."""
        return (self._heading[motion] is not None
                and self.speed(motion) >= _MIN_TRAVEL * self._size)

    def travelling_motions(self) -> list[str]:
        """The motions that move along the ground (those that can follow a path), in order."""
        return [m for m in self._motions if self._travels(m)]

    def _check_motion(self, motion: str) -> None:
        if motion not in self._motions:
            raise InputError(f"unknown motion {motion!r} (valid: {', '.join(self._motions)})")

    def _motion_of(self, node: int) -> str:
        return str(self.graph.motion_of(int(node)))

    def _make_key(self, z: np.ndarray, node: int, state: str, weight: float, src: str, tgt: str,
                  kind: str, source_node: int | None = None,
                  mix: tuple[tuple[int, float], ...] | None = None) -> _Key:
        return _Key(np.asarray(z, np.float32), int(node), state, float(weight), src, tgt,
                    self._root.position.copy(), self._root.yaw, kind,
                    int(node if source_node is None else source_node),
                    ((int(node), 1.0),) if mix is None else mix)

    def _advance_key(self) -> None:
        if self._next is None:
            self._next = self._generate_key()
        self._prev, self._next = self._next, None
        self._key_time += 1

    def _heading_offset(self, edge: Edge, plan: BlendPlan) -> float:
        """Yaw that carries the source body's facing over to the target clip (see
        root_motion.py): a least-squares rotation about the up axis over aligned frame pairs
        of the blend, kept only when it explains at least half of the pairs' mismatch
        (otherwise limb articulation, not heading, is what differs, and the bodies already
        face alike because the graph matched them without any rotation)."""
        if not self.heading_correction:
            return 0.0
        key = (int(edge.src), int(edge.dst))
        if key not in self._yaw_cache:
            # three aligned pairs (start, middle, end): six decodes, so taking a transition
            # for the first time costs no visible hitch
            idx = np.unique([0, len(plan) // 2, len(plan) - 1])
            a = self.character.codec.decode(self._z[plan.source[idx]]).reshape(-1, 3)
            b = self.character.codec.decode(self._z[plan.target[idx]]).reshape(-1, 3)
            angle = fit_yaw(a, b, self.up_axis)
            rot = yaw_matrix(angle, self.up_axis)
            before = float(((a - b) ** 2).sum())
            after = float(((a - b @ rot.T) ** 2).sum())
            self._yaw_cache[key] = angle if after < HEADING_EXPLAINED * before else 0.0
        return self._yaw_cache[key]

    def _stay_edges(self) -> dict[int, Edge]:
        """For motions whose default continuation leaves them (no loop edge found by the
        graph), the in-motion blend edge that keeps them playing: the latest one reachable by
        steps before the exit, so an unrequested motion still loops forever (Sec 4.6)."""
        out: dict[int, Edge] = {}
        edges = self.graph.edges
        for m in self._motions:
            first = self._offsets[m]
            last = first + self.character.frames(m) - 1
            n, exit_edge = first, None
            while n <= last:
                e = self.graph.next_frame(n)
                if e.kind != "step":
                    exit_edge = e
                    break
                n = int(e.dst)
            if exit_edge is None or self._motion_of(int(exit_edge.dst)) == m:
                continue  # the default already loops inside the motion
            exit_node = int(exit_edge.src)
            src, dst = edges.src.astype(np.int64), edges.dst.astype(np.int64)
            cand = np.nonzero((edges.kind != EdgeKind.STEP) & (src >= first) & (src <= exit_node)
                              & (dst >= first) & (dst <= last) & (dst < src + 1))[0]
            if len(cand):
                best = max(cand, key=lambda e: (int(src[e]), -float(edges.cost[e])))
                out[int(src[best])] = self.graph.edge(int(best))
        return out

    def _choose_edge(self) -> Edge:
        n = self._node
        here = self._motion_of(n)
        if (self._target is not None and here == self._target and not self._queue
                and (self._target_node is None or self._target_node == n)):
            self._target = None
            self._target_node = None
        if self._target is not None and here != self._target:
            try:
                return self.graph.next_edge(n, self._target)
            except DynsurfError:
                pass  # not reachable from this frame: play on, the request stays pending
        if self._target is None and n in self._stay:
            return self._stay[n]
        return self.graph.next_frame(n)

    def _queue_blend(self, edge: Edge) -> None:
        plan = plan_edge(edge)
        delta = self._heading_offset(edge, plan)
        w_prev = 0.0
        src_m = self._motion_of(int(edge.src))
        # blend frame 0 (a = 0) is the source frame already shown, except for a one-frame
        # edge (a cut of a closed cyclic clip: its only frame is the target frame itself)
        for t in range(1, len(plan)) if len(plan) > 1 else [0]:
            a = float(plan.weight[t])
            s, g = int(plan.source[t]), int(plan.target[t])
            self._queue.append(_BlendFrame(
                z=(1.0 - a) * self._z[s] + a * self._z[g],
                velocity=(1.0 - a) * self._vel[s] + a * self._vel[g],
                height=(1.0 - a) * self._height[s] + a * self._height[g],
                dyaw=(a - w_prev) * delta,
                source=s, target=g, weight=a, kind=str(edge.kind),
                mix=((s, 1.0 - a), (g, a)),
            ))
            w_prev = a
        self._blend_motions = (src_m, self._motion_of(int(edge.dst)))
        self.transitions_taken += 1

    def _steer(self) -> None:
        """Follow mode: turn towards the path and fire its actions (outside blends)."""
        f = self._follower
        if f is None or f.done:
            return
        desired, fired = f.update(self._root.ground_xy())
        for act in fired:
            self._action_motion = act
            self.request(act)
        if self._queue:
            return
        theta = self._heading[self.current_motion]
        if theta is None:
            return
        err = wrap_angle(desired - (self._root.yaw + theta))
        limit = _MAX_TURN_RAD_PER_S / self.source_fps
        self._root.turn(float(np.clip(_STEER_GAIN * err, -limit, limit)))

    def _action_finished(self) -> bool:
        """The path action's motion played once: at its last frame or a full clip's length."""
        m = self._action_motion
        if m is None or self.current_motion != m or self._queue:
            return False
        last = self._offsets[m] + self.character.frames(m) - 1
        return self._node >= last or self._in_motion >= self.character.frames(m) - 1

    def _rewind_lookahead(self) -> None:
        """Forget a key generated ahead only as the interpolation partner of the frames shown
        so far (output faster than capture), so a request shapes the very next output frame
        instead of the one after it. Not while following a path (its actions fire inside key
        generation and must not be lost)."""
        if self._next is None or self._snapshot is None or self._follower is not None:
            return
        node, root, queue, in_motion, blend_motions, taken, fam, target, flags = self._snapshot
        self._node, self._root, self._queue = node, root, queue
        self._in_motion, self._blend_motions, self.transitions_taken = (
            in_motion, blend_motions, taken)
        self._fam = fam.copy() if fam is not None else None
        self._target, self._target_node = target
        self._exit, self._stopping, self._steer_req = flags
        self._next = None

    def _generate_key(self) -> _Key:
        self._snapshot = (self._node, self._root.copy(), deque(self._queue), self._in_motion,
                          getattr(self, "_blend_motions", None), self.transitions_taken,
                          self._fam.copy() if self._fam is not None else None,
                          (self._target, self._target_node),
                          (self._exit, self._stopping, self._steer_req))
        if self._fam is not None:
            key = self._family_key()
            if key is not None:
                return key
        if self._fam is None and self._steer_req is not None and self._enter_family():
            key = self._family_key()
            if key is not None:
                return key
        if self._follower is not None:
            self._steer()
            if self._action_finished():
                self._action_motion = None
                self.request(self._follow_motion or self.current_motion)
        if not self._queue:
            edge = self._choose_edge()
            if edge.kind == "step":
                n = int(edge.dst)
                self._in_motion += 1
                self._node = n
                self._root.advance(self._vel[n], self._height[n])
                m = self._motion_of(n)
                return self._make_key(self._z[n], n, "play", 0.0, m, m, "step")
            self._queue_blend(edge)
        b = self._queue.popleft()
        self._root.turn(b.dyaw)
        self._root.advance(b.velocity, b.height)
        self._node = b.target
        src_m, tgt_m = self._blend_motions
        if not self._queue:
            self._in_motion = 0
        return self._make_key(b.z, b.target, "blend", b.weight, src_m, tgt_m, b.kind, b.source,
                              b.mix)


def _range_distance(family: Family, speed: float) -> float:
    """How far `speed` lies outside the family's speed range (0 inside)."""
    lo, hi = family.speed_range
    return max(lo - speed, 0.0, speed - hi)
