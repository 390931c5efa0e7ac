"""Transition smoothness of the Player (goal: ratio <= 1.5 on the sample).

For every ordered motion pair (a, b) and several request phases, the Player plays `a`,
receives `request(b)` and runs until it plays `b`; loops are measured by playing each motion
for three clip lengths with no request. Per output frame t the *peak per-vertex
acceleration* is P(t) = max_v |x_v(t+1) - 2 x_v(t) + x_v(t-1)| in world coordinates (root
motion applied). The ratio of a transition is max P over its blend frames (plus one frame on
either side) divided by the 95th percentile of P over the captured motions (each clip's
decoded frames with its captured root, no blending): 1.0 = as smooth as capture.

Default character: the full-res sample with the default `dynsurf` codec (built once and
cached, as for benchmarks/playback.py); `--resolution low --codec pca --latent 32` measures
the small character the tests use.

Run: .venv/bin/python benchmarks/transitions.py [--character PATH]"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _character import ROOT, add_character_args, character_from_args  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "transitions.json"
GOAL = 1.5


def peak_acceleration(frames: np.ndarray) -> np.ndarray:
    """(T, N, 3) -> (T,) with P(t) for t = 1..T-2 and NaN at both ends."""
    out = np.full(len(frames), np.nan)
    if len(frames) >= 3:
        acc = frames[2:] - 2 * frames[1:-1] + frames[:-2]
        out[1:-1] = np.linalg.norm(acc, axis=2).max(axis=1)
    return out


def captured_reference(ch) -> tuple[float, dict[str, float], np.ndarray]:
    """Pooled p95, per-motion p95, and P of every captured frame (global node order; the
    ends of each clip take their neighbour's value)."""
    per_motion, pooled, per_node = {}, [], []
    for m in ch.motions:
        v = ch.codec.decode(ch.latents[m]) + ch.roots[m][:, None, :]
        p = peak_acceleration(v)
        per_motion[m] = float(np.percentile(p[1:-1], 95))
        pooled.append(p[1:-1])
        p[0], p[-1] = p[1], p[-2]
        per_node.append(p)
    return (float(np.percentile(np.concatenate(pooled), 95)), per_motion,
            np.concatenate(per_node))


def blend_windows(states: list[str]) -> list[tuple[int, int]]:
    """[first, last] index ranges of consecutive blend frames."""
    out, start = [], None
    for i, s in enumerate(states):
        if s == "blend" and start is None:
            start = i
        if s != "blend" and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(states) - 1))
    return out


def window_peak(P: np.ndarray, windows: list[tuple[int, int]]) -> float:
    vals = [np.nanmax(P[max(a - 1, 0): b + 2]) for a, b in windows]
    return float(max(vals)) if vals else float("nan")


def window_excess(P: np.ndarray, ref: np.ndarray, windows: list[tuple[int, int]]) -> float:
    vals = [np.nanmax(P[max(a - 1, 0): b + 2] / ref[max(a - 1, 0): b + 2]) for a, b in windows]
    return float(max(vals)) if vals else float("nan")


def frame_reference(frames_info: list[tuple[int, int]], cap: np.ndarray, p95: float
                    ) -> np.ndarray:
    """Per output frame: max(p95, captured P of the source and target frames it shows)."""
    return np.array([max(p95, cap[s], cap[g]) for s, g in frames_info])


def measure_pair(player, a: str, b: str, phase: int, cap: np.ndarray, p95: float) -> dict:
    player.reset(a)
    frames, states, nodes = [], [], []
    for _ in range(phase + 2):
        f = player.step()
        frames.append(f.vertices)
        states.append(f.state)
        nodes.append((f.source_node, f.node))
    req_at = len(frames)
    player.request(b)
    limit = 20 * max(player.character.frames(m) for m in player.motions)
    seen_blend, after = False, 0
    first_blend = None
    for _ in range(limit):
        f = player.step()
        frames.append(f.vertices)
        states.append(f.state)
        nodes.append((f.source_node, f.node))
        if f.state == "blend" and first_blend is None:
            first_blend = len(frames) - 1
        seen_blend |= f.state == "blend"
        if seen_blend and f.state == "play" and f.motion == b:
            after += 1
            if after >= 2:
                break
    P = peak_acceleration(np.stack(frames))
    wins = [w for w in blend_windows(states) if w[1] >= req_at]
    return {
        "peak": window_peak(P, wins),
        "excess": window_excess(P, frame_reference(nodes, cap, p95), wins),
        "frames_to_blend": None if first_blend is None else first_blend - req_at + 1,
        "reached": after >= 2,
    }


def measure_loops(player, m: str, cap: np.ndarray, p95: float) -> dict:
    player.reset(m)
    n = 3 * player.character.frames(m)
    frames, states, motions, nodes = [], [], [], []
    for _ in range(n):
        f = player.step()
        frames.append(f.vertices)
        states.append(f.state)
        motions.append(f.motion)
        nodes.append((f.source_node, f.node))
    P = peak_acceleration(np.stack(frames))
    wins = blend_windows(states)
    return {"peak": window_peak(P, wins), "loops": len(wins),
            "excess": window_excess(P, frame_reference(nodes, cap, p95), wins),
            "stayed": all(x == m for x in motions)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_character_args(ap, "measure")
    ap.add_argument("--phases", type=int, default=4, help="request phases per pair")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(2)
    from dynsurf.bundle import load_character
    from dynsurf.synth.player import Player

    path = character_from_args(args)
    ch = load_character(path)
    t0 = time.perf_counter()
    ref, ref_motion, cap = captured_reference(ch)
    player = Player(ch)
    rows = []
    for a in ch.motions:
        for b in ch.motions:
            if a == b:
                continue
            T = ch.frames(a)
            res = [measure_pair(player, a, b, int(k * T / args.phases), cap, ref)
                   for k in range(args.phases)]
            peaks = [r["peak"] for r in res if np.isfinite(r["peak"])]
            exc = [r["excess"] for r in res if np.isfinite(r["excess"])]
            rows.append({
                "pair": f"{a}->{b}", "ratio_max": max(peaks) / ref if peaks else None,
                "excess_max": max(exc) if exc else None,
                "ratio_mean": float(np.mean(peaks)) / ref if peaks else None,
                "frames_to_blend": [r["frames_to_blend"] for r in res],
                "reached": all(r["reached"] for r in res),
            })
    loops = []
    for m in ch.motions:
        r = measure_loops(player, m, cap, ref)
        loops.append({"motion": m, "ratio": r["peak"] / ref if np.isfinite(r["peak"]) else None,
                      "excess": r["excess"] if np.isfinite(r["excess"]) else None,
                      "loops": r["loops"], "stayed_in_motion": r["stayed"]})
    elapsed = time.perf_counter() - t0

    print(f"character {path} ({ch.meta['codec']['name']}, {ch.num_vertices} vertices)")
    print(f"captured 95th percentile of per-frame peak acceleration: {ref:.5f} {ch.units}/frame^2")
    print(f"{'pair':<22}{'max ratio':>10}{'mean':>8}{'excess':>8}  frames request->blend")
    for r in rows:
        mx = "-" if r["ratio_max"] is None else f"{r['ratio_max']:.2f}"
        mean = "-" if r["ratio_mean"] is None else f"{r['ratio_mean']:.2f}"
        ex = "-" if r["excess_max"] is None else f"{r['excess_max']:.2f}"
        print(f"{r['pair']:<22}{mx:>10}{mean:>8}{ex:>8}  {r['frames_to_blend']}"
              + ("" if r["reached"] else "  (target not reached)"))
    print(f"{'loop':<22}{'ratio':>10}{'loops':>8}{'excess':>8}")
    for r in loops:
        rt = "-" if r["ratio"] is None else f"{r['ratio']:.2f}"
        ex = "-" if r["excess"] is None else f"{r['excess']:.2f}"
        print(f"{r['motion']:<22}{rt:>10}{r['loops']:>8}{ex:>8}"
              + ("" if r["stayed_in_motion"] else "  (left the motion)"))
    all_ratios = [r["ratio_max"] for r in rows if r["ratio_max"] is not None]
    all_ratios += [r["ratio"] for r in loops if r["ratio"] is not None]
    worst = max(all_ratios)
    excess = [r["excess_max"] for r in rows if r["excess_max"] is not None]
    excess += [r["excess"] for r in loops if r["excess"] is not None]
    cap_peak = float(np.nanmax(cap)) / ref
    print(f"worst ratio {worst:.2f} (goal <= {GOAL}), median {np.median(all_ratios):.2f}; "
          f"worst excess {max(excess):.2f}; the captured clips themselves peak at "
          f"{cap_peak:.2f}x their p95; {elapsed:.1f} s")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "character": str(path), "codec": ch.meta["codec"]["name"],
        "vertices": ch.num_vertices, "captured_p95": ref, "captured_p95_per_motion": ref_motion,
        "pairs": rows, "loops": loops, "worst_ratio": worst, "worst_excess": max(excess),
        "captured_peak_ratio": cap_peak,
        "median_ratio": float(np.median(all_ratios)), "goal": GOAL, "passed": worst <= GOAL,
        "elapsed_s": elapsed,
    }, indent=2))


if __name__ == "__main__":
    main()
