"""Server-side frame rate of the browser viewer (`dynsurf play`).

Three measurements on a sample character:
  unthrottled, no browser   the most frames/s the server can produce (Player step + mesh update)
  unthrottled, one browser  the same while a headless Chromium is connected and rendering
  real time, one browser    the viewer's own loop at the character's 30 fps: frames/s achieved
                            by the server and mesh updates/s actually received by the browser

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
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seconds", type=float, default=8.0, help="length of the real-time run")
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    from dynsurf.view.viewer import Viewer
    from dynsurf.view.viewer_source import open_source

    char = args.character or sample_character(args.resolution, args.codec, minutes=0.5)
    source = open_source(char)
    n_vertices = int(source.character.num_vertices)  # type: ignore[attr-defined]
    results: dict[str, object] = {
        "character": str(char), "vertices": n_vertices,
    }
    viewer = Viewer(source, port=8765)
    try:
        results["unthrottled_no_browser"] = unthrottled(viewer, args.frames)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 800, "height": 600})
            received: list[float] = []

            def on_ws(ws) -> None:  # noqa: ANN001
                ws.on("framereceived", lambda _payload: received.append(time.perf_counter()))

            page.on("websocket", on_ws)
            page.goto(viewer.url)
            page.wait_for_selector("canvas", timeout=60_000)
            page.get_by_text("Motion:").first.wait_for(timeout=60_000)
            time.sleep(2.0)
            results["unthrottled_one_browser"] = unthrottled(viewer, args.frames)

            viewer.start()
            time.sleep(1.0)
            f0, r0, t0 = viewer.stats.frames, len(received), time.perf_counter()
            end = t0 + args.seconds
            while time.perf_counter() < end:
                page.wait_for_timeout(100)  # lets Playwright deliver websocket events
            dt = time.perf_counter() - t0
            results["realtime_one_browser"] = {
                "target_fps": viewer.display_fps,
                "server_fps": (viewer.stats.frames - f0) / dt,
                "browser_messages_per_s": (len(received) - r0) / dt,
                "step_ms": viewer.stats.step_ms,
                "send_ms": viewer.stats.send_ms,
                "seconds": dt,
            }
            browser.close()
    finally:
        viewer.stop()

    out = ROOT / "benchmarks" / "results" / "viewer_fps.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    runs = json.loads(out.read_text()) if out.is_file() else {}
    runs[f"{char.parent.name}/{char.name}"] = results  # one entry per character measured
    out.write_text(json.dumps(runs, indent=2) + "\n")
    u0, u1 = results["unthrottled_no_browser"], results["unthrottled_one_browser"]
    rt = results["realtime_one_browser"]
    print(f"viewer frame rate, {char.name} ({n_vertices} vertices)")
    print(f"{'measurement':34} {'fps':>8} {'ms/frame':>9}")
    print(f"{'unthrottled, no browser':34} {u0['fps']:8.1f} {u0['ms_per_frame']:9.2f}")
    print(f"{'unthrottled, one browser':34} {u1['fps']:8.1f} {u1['ms_per_frame']:9.2f}")
    print(f"{'real time (target 30), server':34} {rt['server_fps']:8.1f}")
    print(f"{'real time, websocket msgs at browser':34} {rt['browser_messages_per_s']:8.1f}")
    print(f"  step {rt['step_ms']:.2f} ms, send {rt['send_ms']:.2f} ms per frame -> {out}")


if __name__ == "__main__":
    main()
