"""Server-side frame rate of the browser viewer (`dynsurf play`).

Measurements on a sample character:
  unthrottled, no browser   the most frames/s the server can produce (Player step + mesh update)
  real time, no browser     the viewer's own loop at the output rate, nobody watching (as when
                            the browser runs on another machine)
  unthrottled, one browser  the same while a headless Chromium is connected and rendering on
                            the same cores
  real time, one browser    the viewer's own loop with that browser: frames/s achieved by the
                            server, and websocket messages/s received by the browser

Usage: .venv/bin/python benchmarks/viewer_fps.py [--resolution low|full] [--codec dynsurf]
       .venv/bin/python benchmarks/viewer_fps.py --character dynsurf-demo/character
Writes benchmarks/results/viewer_fps.json."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._character import sample_character  # noqa: E402

CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--enable-unsafe-swiftshader",
]


def unthrottled(viewer, frames: int) -> dict[str, float]:  # noqa: ANN001
    t0 = time.perf_counter()
    for _ in range(frames):
        viewer.advance()
    dt = time.perf_counter() - t0
    return {"frames": frames, "fps": frames / dt, "ms_per_frame": 1e3 * dt / frames}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="low", choices=["low", "full"])
    ap.add_argument("--codec", default="dynsurf")
    ap.add_argument("--character", type=Path, help="use this bundle (e.g. dynsurf-demo/character)")
    ap.add_argument("--fps", type=float, help="Player output rate (default: the character's)")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seconds", type=float, default=8.0, help="length of the real-time run")
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    from dynsurf.view.viewer import Viewer
    from dynsurf.view.viewer_source import open_source

    char = args.character or sample_character(args.resolution, args.codec, minutes=0.5)
    source = open_source(char, fps=args.fps)
    n_vertices = int(source.character.num_vertices)  # type: ignore[attr-defined]
    results: dict[str, object] = {
        "character": str(char), "vertices": n_vertices,
    }
    viewer = Viewer(source, port=8765)
    try:
        results["unthrottled_no_browser"] = unthrottled(viewer, args.frames)
        # the viewer's own loop with nobody watching: what the server sustains when the
        # browser runs on another machine (over SSH) instead of on these same cores
        viewer.start()
        time.sleep(1.0)
        f0, t0 = viewer.stats.frames, time.perf_counter()
        time.sleep(min(args.seconds, 5.0))
        results["realtime_no_browser"] = {
            "server_fps": (viewer.stats.frames - f0) / (time.perf_counter() - t0),
            "step_ms": viewer.stats.step_ms,
        }
        viewer.playing = False  # the loop idles; the next measurement steps by hand
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 800, "height": 600})
            sockets: list = []
            page.on("websocket", lambda ws: sockets.append(ws))
            page.goto(viewer.url)
            page.wait_for_selector("canvas", timeout=60_000)
            page.get_by_text("Motion:").first.wait_for(timeout=60_000)
            time.sleep(2.0)
            results["unthrottled_one_browser"] = unthrottled(viewer, args.frames)

            viewer.playing = True
            time.sleep(1.0)

            def run_for(seconds: float) -> tuple[float, float]:
                f0, t0 = viewer.stats.frames, time.perf_counter()
                while time.perf_counter() < t0 + seconds:
                    page.wait_for_timeout(100)  # lets Playwright deliver its events
                dt = time.perf_counter() - t0
                return (viewer.stats.frames - f0) / dt, dt

            server_fps, dt = run_for(args.seconds)
            step_ms, send_ms = viewer.stats.step_ms, viewer.stats.send_ms
            # then count what reaches the browser; Playwright copies every websocket payload
            # into this process to report it, which itself costs CPU, so measured apart
            received: list[float] = []
            for ws in sockets:
                ws.on("framereceived", lambda _payload: received.append(time.perf_counter()))
            fps_counting, dt2 = run_for(min(args.seconds, 4.0))
            results["realtime_one_browser"] = {
                "target_fps": viewer.display_fps,
                "server_fps": server_fps,
                "step_ms": step_ms,
                "send_ms": send_ms,
                "seconds": dt,
                "browser_messages_per_s": len(received) / dt2,
                "server_fps_while_counting": fps_counting,
            }
            browser.close()
    finally:
        viewer.stop()

    out = ROOT / "benchmarks" / "results" / "viewer_fps.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    runs = json.loads(out.read_text()) if out.is_file() else {}
    key = f"{char.parent.name}/{char.name}" + (f"@{args.fps:g}fps" if args.fps else "")
    runs[key] = results  # one entry per character (and rate) measured
    out.write_text(json.dumps(runs, indent=2) + "\n")
    u0, u1 = results["unthrottled_no_browser"], results["unthrottled_one_browser"]
    rt = results["realtime_one_browser"]
    print(f"viewer frame rate, {char.name} ({n_vertices} vertices)")
    print(f"{'measurement':34} {'fps':>8} {'ms/frame':>9}")
    print(f"{'unthrottled, no browser':34} {u0['fps']:8.1f} {u0['ms_per_frame']:9.2f}")
    print(f"{'unthrottled, one browser':34} {u1['fps']:8.1f} {u1['ms_per_frame']:9.2f}")
    r0 = results["realtime_no_browser"]
    print(f"{'real time, no browser, server':34} {r0['server_fps']:8.1f}")
    target = f"real time (target {rt['target_fps']:g}), server"
    print(f"{target:34} {rt['server_fps']:8.1f}")
    print(f"{'real time, websocket msgs at browser':34} {rt['browser_messages_per_s']:8.1f}")
    print(f"  step {rt['step_ms']:.2f} ms, send {rt['send_ms']:.2f} ms per frame -> {out}")


if __name__ == "__main__":
    main()
