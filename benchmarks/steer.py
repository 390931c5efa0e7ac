"""Steering figures (docs/steering.md): speed tracking and settle time over a speed schedule,
heading settle, foot skating against the capture, smoothness (vertex acceleration) and the
per-frame cost of a steered step, on the sample character (low resolution, PCA codec by
default). Then turning by blending turning members and stopping, on the sample with its
derived clips (`TURNING_CLIPS`: walk_left, walk_right, stand): heading settle with blending
against the curvature only (the plain sample), the turning members' weights and their share of
the turn, foot slide against the captured straight and turning clips, and stop() (time to
stand still, root speed after, any pop). The runs go through the library call behind `dynsurf
render --script` (`synth.drivers.script_frames` on a parsed script). Prints a table and
writes JSON.

    python benchmarks/steer.py [--character BUNDLE] [--turning-character BUNDLE]
                               [--out benchmarks/results/steer.json]"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _character import add_character_args, character_from_args  # noqa: E402

#: the speed schedule (units/s), each held HOLD seconds, and the settle tolerance
SCHEDULE = (0.8, 1.6, 2.4, 1.0)
HOLD = 4.0
TOL = 0.05
HEADING_TOL_DEG = 5.0
#: the sample's clips for the turning and stopping figures
TURNING_CLIPS = "walk,run,walk_left,walk_right,stand"
#: a turning script: straight, left at a walk, right faster, left at a walk again
TURN_SCRIPT = "steer 1.3 0 2s, steer 1.3 90 3s, steer 2.2 -30 3s, steer 1.2 150 3s"


def ground(ch, pos: np.ndarray) -> np.ndarray:
    """`(T, 3)` world points -> `(T, 2)` ground coordinates."""
    from dynsurf.synth.root_motion import to_ground

    return to_ground(pos, ch.up_axis)


def centred_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Moving mean of `(T, ...)` over a centred window of `n` frames (NaN where it does not
    fit): one blended cycle removes the stride's periodic sway."""
    out = np.full(x.shape, np.nan)
    c = np.cumsum(np.concatenate([np.zeros((1, *x.shape[1:])), x]), axis=0)
    h = n // 2
    for t in range(h, len(x) - (n - h) + 1):
        out[t] = (c[t - h + n] - c[t - h]) / n
    return out


def cycle_frames(player, speed: float) -> int:
    """Keys per blended cycle at the weights for `speed`."""
    from dynsurf.synth.steer import speed_weights

    f = player.families[0]
    L = np.array([e - s for s, e in f.cycles], float)
    w, _ = speed_weights(np.array(f.speeds), L, speed)
    return max(2, int(round(float((w * L).sum()))))


def speed_tracking(ch) -> dict:
    from dynsurf.synth.drivers import script_frames
    from dynsurf.synth.player import Player
    from dynsurf.synth.script import parse_script

    p = Player(ch, motion=ch.graph.families[0].members[0])
    script = ", ".join(f"steer {s:g} 0 {HOLD:g}s" for s in SCHEDULE)
    frames = list(script_frames(p, parse_script(script, ch.motions)))
    fps = p.fps
    g = ground(ch, np.array([f.position for f in frames]))
    sp = np.concatenate([[0.0], np.linalg.norm(np.diff(g, axis=0), axis=1) * fps])  # (T,)
    lo, hi = ch.graph.families[0].speed_range
    n = int(round(HOLD * fps))
    rows = []
    for k, req in enumerate(SCHEDULE):
        goal = min(max(req, lo), hi)
        win = cycle_frames(p, goal)
        avg = centred_mean(sp, win)
        seg = avg[k * n : (k + 1) * n]
        steady = seg[n // 2 : n - win // 2]
        steady = steady[np.isfinite(steady)]
        err = float(abs(steady.mean() - goal) / goal)
        ok = np.abs(seg - goal) <= TOL * goal
        valid = np.isfinite(seg)
        settle = math.nan
        last = min(int(np.nonzero(valid)[0][-1]), n - win // 2 - 1)  # window inside the hold
        for t in range(n):
            if valid[t] and ok[t:last + 1].all():
                settle = t / fps
                break
        rows.append({"request": req, "goal": goal, "clamped": req != goal,
                     "steady_mean": float(steady.mean()), "steady_error": err,
                     "settle_s": settle})
    return {"rows": rows, "notes": list(p.steer_notes), "range": [lo, hi]}


def member_weights(ch, frame) -> dict[str, float]:
    """Motion -> total weight of its captured frames in `frame`'s mix."""
    off = ch.frame_offsets()
    out: dict[str, float] = {}
    for n, w in zip(frame.mix_nodes, frame.mix_weights, strict=True):
        m = next(m for m in ch.motions if off[m] <= n < off[m] + ch.frames(m))
        out[m] = out.get(m, 0.0) + float(w)
    return out


def turned_edge_deviation(ch, frames: list) -> float:
    """Mean relative edge-length deviation (`dynsurf eval`'s blend measure) of the frames that
    mix turned-back turning members: |l / l_ref - 1| over mesh edges, l_ref the same weighted
    mix of the edge lengths of the captured frames they mix (edge lengths ignore the turn)."""
    import importlib

    try:  # the fitted-model pipeline moved from codec/ to model/
        ev = importlib.import_module("dynsurf.model.evaluate")
    except ModuleNotFoundError:
        ev = importlib.import_module("dynsurf.codec.evaluate")
    z = ch.all_latents()
    edges = ev.mesh_edges(ch.faces, ch.codec.decode(np.asarray(z[:8], np.float32)))
    dev = []
    for f in frames:
        if not np.any(f.mix_yaws):
            continue
        parts = ch.codec.decode(np.asarray(z[f.mix_nodes], np.float32))
        ref = f.mix_weights @ ev.edge_lengths(parts, edges)
        dev.append(float(np.abs(ev.edge_lengths(f.vertices, edges) / ref - 1.0).mean()))
    return float(np.mean(dev)) if dev else math.nan


def turning(ch, plain) -> dict:
    """Turning by blending turning members on `ch` (the sample with turning clips) against the
    curvature only on `plain` (the sample without): heading settle, weights, the blend's
    share of the turn, foot slide, vertex acceleration."""
    from dynsurf.synth.drivers import script_frames
    from dynsurf.synth.player import Player
    from dynsurf.synth.script import parse_script

    fam = ch.graph.families[0]
    turners = [m for m in fam.members if fam.turning(m)]
    out: dict = {"members": {m: {"speed": fam.speed(m), "turn_deg_s": fam.turn(m)}
                             for m in fam.members},
                 "heading_blend": heading_settle(ch), "heading_curvature": heading_settle(plain)}
    # weights through a 90 degree request at 1.3 m/s, and going straight before it
    p = Player(ch, motion=fam.straight[0])
    p.steer(1.3, p.heading)
    straight = [p.step() for _ in range(int(2 * p.fps))]
    p.steer(1.3, p.heading + 90.0)
    turn = [p.step() for _ in range(int(3 * p.fps))]
    w_turn = np.array([sum(member_weights(ch, f).get(m, 0.0) for m in turners) for f in turn])
    w_straight = [sum(member_weights(ch, f).get(m, 0.0) for m in turners) for f in straight]
    # the blend's turn rate (sum of weight x member turn rate) against the yaw's
    blend_rate = np.array([sum(w * fam.turn(m) for m, w in member_weights(ch, f).items()
                               if m in turners) for f in turn])
    yaw_rate = np.degrees(np.diff([f.yaw for f in [straight[-1], *turn]])) * p.fps
    busy = np.abs(yaw_rate) > 1.0
    out.update({"turning_weight_max": float(w_turn.max()),
                "turning_weight_mean_first_s": float(w_turn[: int(p.fps)].mean()),
                "turning_weight_straight_max": float(max(w_straight[int(p.fps):])),
                "turning_weight_entering_max": float(max(w_straight[: int(p.fps)])),
                "turning_weight_end": float(w_turn[-1]),
                "blend_share_of_turn": float(np.abs(blend_rate[busy]).sum()
                                             / np.abs(yaw_rate[busy]).sum())})
    # foot slide and smoothness over a turning script, with blending and curvature only
    size = Player(ch).size
    feet = foot_vertices(ch)
    for name, c in (("blend", ch), ("curvature", plain)):
        q = Player(c, motion="walk")
        fr = list(script_frames(q, parse_script(TURN_SCRIPT, c.motions)))
        out[f"skate_{name}"] = skating(c, fr, foot_vertices(c), Player(c).size)
        out[f"max_accel_{name}"] = max_accel(fr)
        if name == "blend":
            out["turned_edge_deviation"] = turned_edge_deviation(c, fr)
    cap = {}
    for m in [*fam.straight, *turners]:
        q = Player(ch, motion=m)
        n = int(8 * q.fps) if m in fam.straight else ch.frames(m) - 1  # a turning clip: once
        cap[m] = skating(ch, [q.step() for _ in range(n)], feet, size)
    out["captured_skate"] = cap
    out["captured_straight_mean"] = float(np.mean([cap[m] for m in fam.straight]))
    out["captured_turning_mean"] = float(np.mean([cap[m] for m in turners]))
    out["script"] = TURN_SCRIPT
    return out


def stopping(ch) -> dict:
    """stop() from 2 m/s (a walk-run blend) on `ch`: the rest motion, time until the root stops
    (speed below 1 % of the request for good), the root speed after, the largest vertex
    acceleration from the stop on against the captured clips'."""
    from dynsurf.synth.player import Player
    from dynsurf.synth.root_motion import to_ground

    p = Player(ch, motion="walk")
    rest = p.rest_motion()
    p.steer(2.0, p.heading)
    before = [p.step() for _ in range(int(3 * p.fps))]
    p.stop()
    after = [p.step() for _ in range(int(4 * p.fps))]
    g = to_ground(np.array([f.position for f in [before[-1], *after]]), ch.up_axis)
    sp = np.linalg.norm(np.diff(g, axis=0), axis=1) * p.fps  # (T,)
    moving = np.nonzero(sp >= 0.02)[0]
    t_stop = float((moving[-1] + 1) / p.fps) if len(moving) else 0.0
    motions = [f.motion for f in after]
    cap = max(max_accel([q.step() for _ in range(90)])
              for q in (Player(ch, motion=m) for m in ch.graph.families[0].straight))
    return {"rest_motion": rest, "time_to_stop_s": t_stop if t_stop < 4.0 else math.nan,
            "speed_after_mean": float(sp[int(2 * p.fps):].mean()),
            "ends_in": motions[-1], "via": list(dict.fromkeys(motions)),
            "max_accel": max_accel(before[-2:] + after), "captured_max_accel": cap}


def heading_settle(ch, speed: float = 1.3) -> dict:
    from dynsurf.synth.player import Player
    from dynsurf.synth.root_motion import wrap_angle

    p = Player(ch, motion=ch.graph.families[0].members[0])
    p.steer(speed, p.heading)
    for _ in range(int(2 * p.fps)):
        p.step()
    goal = p.heading + 90.0
    p.steer(speed, goal)
    pos, ctrl = [], []
    for _ in range(int(4 * p.fps)):
        f = p.step()
        pos.append(f.position)
        ctrl.append(p.heading)
    g = ground(ch, np.array(pos))
    win = cycle_frames(p, speed)
    d = centred_mean(np.diff(g, axis=0), win)  # (T - 1, 2) cycle-mean travel
    travel = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    out = {}
    for name, h in (("controller", np.array(ctrl)), ("path", travel)):
        err = np.array([abs(math.degrees(wrap_angle(math.radians(x - goal)))) for x in h])
        valid = np.isfinite(err)
        settle = math.nan
        for t in range(len(err)):
            if valid[t] and (err[t:][valid[t:]] <= HEADING_TOL_DEG).all():
                settle = t / p.fps
                break
        out[name] = settle
    return {"speed": speed, "settle_controller_s": out["controller"],
            "settle_path_s": out["path"]}


def foot_vertices(ch) -> list[np.ndarray]:
    """Two sets of sole vertices (left, right): the lowest 3 % of the first walk frame, split
    by the sign of the lateral coordinate."""
    from dynsurf.synth.root_motion import ground_basis, travel_heading

    f = ch.graph.families[0]
    m = f.members[0]
    v = ch.codec.decode(ch.latents[m][:1])[0].astype(np.float64)
    h1, h2, up = ground_basis(ch.up_axis)
    height = v @ up
    low = np.nonzero(height <= np.quantile(height, 0.03))[0]
    theta = travel_heading(ch.roots[m], ch.up_axis) or 0.0
    side = -math.sin(theta) * (v @ h1) + math.cos(theta) * (v @ h2)  # lateral coordinate
    mid = float(np.median(side[low]))
    return [low[side[low] < mid], low[side[low] >= mid]]


def skating(ch, frames: list, feet: list[np.ndarray], size: float) -> float:
    """Mean horizontal speed (units/s) of a planted foot's lowest vertices: each frame, a
    foot's lowest quarter of sole vertices; the foot is planted when their mean height is
    within 1.5 % of the character size of its floor (the 2nd percentile of that height over
    the run) and they move slower than 0.3 sizes per second to the next frame."""
    from dynsurf.synth.root_motion import ground_basis

    _, _, up = ground_basis(ch.up_axis)
    fps = 1.0 / max(frames[1].time - frames[0].time, 1e-9)
    V = np.array([f.vertices for f in frames], np.float64)  # (T, N, 3)
    speeds = []
    for idx in feet:
        P = V[:, idx]  # (T, n, 3)
        h = P @ up  # (T, n)
        k = max(1, len(idx) // 4)
        order = np.argsort(h, axis=1)[:, :k]  # (T, k) lowest at each frame
        lowest = np.take_along_axis(h, order, axis=1).mean(axis=1)  # (T,)
        here = np.take_along_axis(P[:-1], order[:-1, :, None], axis=1)  # (T - 1, k, 3)
        there = np.take_along_axis(P[1:], order[:-1, :, None], axis=1)  # same vertices
        hv = (there - here) * fps
        hv = hv - (hv @ up)[..., None] * up
        s = np.linalg.norm(hv, axis=2).mean(axis=1)  # (T - 1,)
        floor = float(np.percentile(lowest, 2))
        planted = (lowest[:-1] <= floor + 0.015 * size) & (s < 0.3 * size)
        speeds.append(s[planted])
    allv = np.concatenate(speeds)
    return float(allv.mean()) if len(allv) else math.nan


def max_accel(frames: list) -> float:
    """Largest frame-to-frame vertex acceleration (second difference, units/frame^2)."""
    V = np.array([f.vertices for f in frames], np.float64)
    return float(np.linalg.norm(np.diff(V, n=2, axis=0), axis=2).max())


def capture_and_steered(ch, seconds: float = 8.0) -> dict:
    from dynsurf.synth.drivers import script_frames
    from dynsurf.synth.player import Player
    from dynsurf.synth.script import parse_script

    fam = ch.graph.families[0]
    p0 = Player(ch)
    size = p0.size
    feet = foot_vertices(ch)
    captured = {}
    cap_frames = []
    for m in fam.members:
        p = Player(ch, motion=m)
        fr = [p.step() for _ in range(int(seconds * p.fps))]
        captured[m] = skating(ch, fr, feet, size)
        cap_frames.append(max_accel(fr))
    lo, hi = fam.speed_range
    lo, hi = lo * 1.001, hi * 0.999  # inside the range (no clamp note)
    mid = 0.5 * (lo + hi)
    script = (f"steer {lo:.3f} 0 3s, steer {mid:.3f} 0 3s, steer {mid:.3f} 90 3s, "
              f"steer {hi:.3f} 0 3s, steer {mid:.3f} -60 3s")
    p = Player(ch, motion=fam.members[0])
    fr = list(script_frames(p, parse_script(script, ch.motions)))
    steered = skating(ch, fr, feet, size)
    cap = float(np.mean(list(captured.values())))
    return {"captured_skate": captured, "captured_mean": cap, "steered_skate": steered,
            "skate_ratio": steered / cap if cap > 0 else math.nan,
            "captured_max_accel": max(cap_frames), "steered_max_accel": max_accel(fr),
            "script": script}


def cost(ch, frames: int = 300) -> dict:
    from dynsurf.synth.player import Player

    fam = ch.graph.families[0]
    lo, hi = fam.speed_range
    out = {}
    for name in ("play", "steer"):
        p = Player(ch, motion=fam.members[0])
        if name == "steer":
            p.steer(0.5 * (lo + hi), 45.0)
        for _ in range(30):
            p.step()
        t = time.perf_counter()
        for _ in range(frames):
            p.step()
        out[f"{name}_ms_per_frame"] = (time.perf_counter() - t) / frames * 1e3
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_character_args(ap, "steer")
    ap.set_defaults(codec="pca", latent=32, resolution="low")
    ap.add_argument("--turning-character", type=Path,
                    help=f"bundle with turning members and a rest motion (default: the sample "
                         f"with clips {TURNING_CLIPS})")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/steer.json"))
    args = ap.parse_args()
    from dynsurf.bundle import load_character

    ch = load_character(character_from_args(args))
    if not ch.graph.families:
        raise SystemExit("the character's graph has no motion family")
    res = {"character": str(args.character or "sample"), "family": ch.graph.families[0].name,
           "members": list(ch.graph.families[0].members),
           "speeds": list(ch.graph.families[0].speeds),
           "speed": speed_tracking(ch), "heading": heading_settle(ch),
           "feet": capture_and_steered(ch), "cost": cost(ch)}
    from _character import sample_character

    tch = load_character(args.turning_character or sample_character(
        args.resolution, args.codec, args.latent, minutes=args.minutes, clips=TURNING_CLIPS))
    res["turning"] = turning(tch, ch)
    res["stop"] = stopping(tch)
    res["stop_plain"] = stopping(ch)
    res["turning_cost"] = cost(tch)
    print(f"family {res['family']}: {res['members']} at "
          f"{', '.join(f'{s:.2f}' for s in res['speeds'])} units/s")
    print(f"{'request':>8} {'goal':>6} {'steady':>7} {'error':>7} {'settle s':>8}")
    for r in res["speed"]["rows"]:
        print(f"{r['request']:>8.2f} {r['goal']:>6.2f} {r['steady_mean']:>7.3f} "
              f"{100 * r['steady_error']:>6.1f}% {r['settle_s']:>8.2f}"
              + ("  (clamped)" if r["clamped"] else ""))
    for n in res["speed"]["notes"]:
        print("note:", n)
    h = res["heading"]
    print(f"heading 90 deg at {h['speed']} units/s: within {HEADING_TOL_DEG} deg after "
          f"{h['settle_controller_s']:.2f} s (controller), {h['settle_path_s']:.2f} s "
          "(cycle-mean path direction)")
    f = res["feet"]
    print(f"foot skating: steered {f['steered_skate']:.4f} units/s vs captured "
          f"{f['captured_mean']:.4f} ({f['skate_ratio']:.2f}x); max vertex acceleration "
          f"{f['steered_max_accel']:.4f} vs captured {f['captured_max_accel']:.4f} units/frame^2")
    c = res["cost"]
    print(f"per frame: steer {c['steer_ms_per_frame']:.2f} ms, plain play "
          f"{c['play_ms_per_frame']:.2f} ms (Python, decode included)")
    t = res["turning"]
    print("turning members:", ", ".join(f"{m} {v['speed']:.2f} units/s {v['turn_deg_s']:+.1f} "
                                        "deg/s" for m, v in t["members"].items()))
    hb, hc = t["heading_blend"], t["heading_curvature"]
    print(f"heading 90 deg at 1.3: blending {hb['settle_controller_s']:.2f} s (controller), "
          f"{hb['settle_path_s']:.2f} s (path); curvature only {hc['settle_controller_s']:.2f}"
          f" s, {hc['settle_path_s']:.2f} s")
    print(f"turning weight: max {t['turning_weight_max']:.2f}, mean over the turn's first "
          f"second {t['turning_weight_mean_first_s']:.2f}, going straight "
          f"{t['turning_weight_straight_max']:.2f} (in the first second after entering "
          f"{t['turning_weight_entering_max']:.2f}), settled {t['turning_weight_end']:.2f}; the "
          f"blend turns {100 * t['blend_share_of_turn']:.0f} % of the yaw while turning")
    print(f"foot slide over '{t['script']}': blending {t['skate_blend']:.4f}, curvature only "
          f"{t['skate_curvature']:.4f} units/s; captured straight "
          f"{t['captured_straight_mean']:.4f}, captured turning {t['captured_turning_mean']:.4f}"
          f" ({t['skate_blend'] / t['captured_straight_mean']:.2f}x the straight capture)")
    print(f"max vertex acceleration: blending {t['max_accel_blend']:.4f}, curvature only "
          f"{t['max_accel_curvature']:.4f} units/frame^2; edge-length deviation of the "
          f"turned-back blends {100 * t['turned_edge_deviation']:.2f} %")
    for name in ("stop", "stop_plain"):
        s = res[name]
        print(f"{name}: rest motion {s['rest_motion']}, root stops after "
              f"{s['time_to_stop_s']:.2f} s, speed after {s['speed_after_mean']:.3f} units/s, "
              f"via {' -> '.join(s['via'])}; max vertex acceleration {s['max_accel']:.4f} vs "
              f"captured {s['captured_max_accel']:.4f}")
    c = res["turning_cost"]
    print(f"per frame with turning members: steer {c['steer_ms_per_frame']:.2f} ms, plain play "
          f"{c['play_ms_per_frame']:.2f} ms")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1))
    print("wrote", args.out)


if __name__ == "__main__":
    main()
