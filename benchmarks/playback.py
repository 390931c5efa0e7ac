"""Real-time playback speed of the Player (goal: >= 60 fps sustained for the full-res sample
on 2 cores, request-to-first-transition-frame latency <= 1 frame).

Plays the character for a while at 30 fps output and at 60 fps output (upsampled by latent
interpolation), requesting a different motion every two seconds, and times every `step()`
(decode + blend + root motion: everything but drawing). Latency: after each request, the
number of frames until the output first follows the cheapest route into the target (the
first edge of `graph.transition`), and until the first blend frame.

Run: .venv/bin/python benchmarks/playback.py [--character PATH] [--codec dynsurf]"""

from __future__ import annotations

import os

# A player decodes one frame at a time: a (1, d) x (d, 3N) product, which multi-threaded BLAS
# only slows down (thread wake-ups dominate; measured 0.2 ms vs 1-1.5 ms CPU at 41k outputs).
# Real-time use should run single-threaded BLAS; set the variables yourself to compare.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _character import ROOT, add_character_args, character_from_args  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "playback.json"
GOAL_FPS = 60.0


def on_route(first_edge, frame) -> bool:
    """Does `frame` show the key produced by the route's first edge?"""
    if first_edge.kind == "step":
        return frame.state == "play" and frame.node == first_edge.dst
    return frame.state == "blend"


def run(ch, fps: float, seconds: float) -> dict:
    from dynsurf.synth.player import Player

    p = Player(ch, fps=fps)
    for _ in range(int(fps)):  # warm-up (caches, first decode)
        p.step()
    n = int(seconds * fps)
    every = int(2 * fps)
    times = np.empty(n)
    cpu0 = time.process_time()
    wall0 = time.perf_counter()
    motions = ch.motions
    lat_route, lat_blend = [], []
    pending = None  # [frames since request, target, first edge of the route, route seen]
    k = 0
    for i in range(n):
        if i % every == every // 2:
            target = motions[k % len(motions)]
            if target == p.current_motion:
                k += 1
                target = motions[k % len(motions)]
            k += 1
            p.request(target)
            # the newest key already generated is where the route starts
            route = ch.graph.transition(p.node, target)
            pending = [0, target, route[0] if route else None, False]
        t0 = time.perf_counter()
        f = p.step()
        times[i] = time.perf_counter() - t0
        if pending is not None:
            pending[0] += 1
            if not pending[3] and (pending[2] is None or on_route(pending[2], f)):
                pending[3] = True
                lat_route.append(pending[0])
            if f.state == "blend" and f.target_motion == pending[1]:
                lat_blend.append(pending[0])
                pending = None
    cpu = time.process_time() - cpu0
    wall = time.perf_counter() - wall0
    total = float(times.sum())
    return {
        "output_fps": fps, "frames": n, "sustained_fps": n / total,
        "cpu_ms_per_frame": 1e3 * cpu / n, "cpu_share": cpu / wall,
        "ms_mean": 1e3 * float(times.mean()), "ms_p50": 1e3 * float(np.percentile(times, 50)),
        "ms_p99": 1e3 * float(np.percentile(times, 99)), "ms_max": 1e3 * float(times.max()),
        "latency_frames_to_route_max": max(lat_route) if lat_route else None,
        "latency_frames_to_blend": lat_blend,
        "transitions": p.transitions_taken,
    }


def decode_only(ch, reps: int = 200) -> float:
    z = ch.all_latents()
    t0 = time.perf_counter()
    for i in range(reps):
        ch.codec.decode(z[i % len(z)])
    return reps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_character_args(ap, "play")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from dynsurf.bundle import load_character

    path = character_from_args(args)
    ch = load_character(path)
    dec = decode_only(ch)
    rows = [run(ch, fps, args.seconds) for fps in (ch.fps, 2 * ch.fps)]
    print(f"character {path}: codec {ch.meta['codec']['name']}, {ch.num_vertices} vertices, "
          f"latent {ch.latent_dim}; torch threads {args.threads}")
    print(f"decode alone: {dec:.0f} frames/s")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cpus (wall figures are "
          "only meaningful on an idle machine; CPU ms/frame is what the work costs)")
    print(f"{'output fps':>10}{'sustained':>11}{'mean ms':>9}{'p99 ms':>8}{'max ms':>8}"
          f"{'cpu ms':>8}{'route lat':>10}  frames request->blend")
    for r in rows:
        print(f"{r['output_fps']:>10.0f}{r['sustained_fps']:>11.1f}{r['ms_mean']:>9.2f}"
              f"{r['ms_p99']:>8.2f}{r['ms_max']:>8.2f}{r['cpu_ms_per_frame']:>8.2f}"
              f"{str(r['latency_frames_to_route_max']):>10}"
              f"  {r['latency_frames_to_blend']}")
    ok = all(r["sustained_fps"] >= GOAL_FPS for r in rows)
    print(f"goal >= {GOAL_FPS:.0f} fps sustained: {'met' if ok else 'NOT met'}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "character": str(path), "codec": ch.meta["codec"]["name"], "vertices": ch.num_vertices,
        "latent_dim": ch.latent_dim, "threads": args.threads, "decode_fps": dec, "runs": rows,
        "goal_fps": GOAL_FPS, "passed": ok,
    }, indent=2))


if __name__ == "__main__":
    main()
