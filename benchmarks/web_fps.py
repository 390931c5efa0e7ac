"""Frame rate of the static web player (`dynsurf web`) with 1, 10 and 100 characters.

Writes the site for a character, serves it on 127.0.0.1 and opens `index.html?count=N` in
Debian's headless Chromium (Playwright). For each N it lets the page play and measures:

  fps            frames the page drew per second (requestAnimationFrame, sustained over the
                 measuring window, after a warm-up)
  update us      JavaScript update per character per frame in the running page (Player.step +
                 bones(z)/morph weights + the upload's bookkeeping), as the page's readout
  batch us       the same work repeated back to back (`window.dynsurf.measureUpdate`): the
                 page's clock is coarsened to 100 us, so per-frame samples are noisy
  draw calls     WebGL draw calls per frame (view + shadow map)

and which GL drew (WEBGL_debug_renderer_info). Headless Chromium on a machine without a GPU
draws through SwiftShader (software): its frame rate says little about a real GPU, where the
per-character JavaScript update (goal <= 50 us) is what bounds a crowd.

Usage: .venv/bin/python benchmarks/web_fps.py [--character PATH] [--counts 1,10,100]
       [--seconds 6] [--size 800x600] [--no-shadows] [--gl swiftshader|default]
Writes benchmarks/results/web_fps.json."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from playwright.sync_api import Page

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _character import ROOT, add_character_args, character_from_args  # noqa: E402

sys.path.insert(0, str(ROOT))
from tests.deploy.conftest import serve_directory  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "web_fps.json"
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
]
GL_ARGS = {
    "swiftshader": ["--disable-gpu", "--enable-unsafe-swiftshader"],
    "default": ["--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"],
}


def measure(page: Page, url: str, count: int, seconds: float, warmup: float) -> dict[str, Any]:
    page.goto(url)
    ready = page.evaluate("window.dynsurf.ready")
    page.wait_for_timeout(warmup * 1000)
    f0, t0 = page.evaluate("[window.dynsurf.stats().frames, performance.now()]")
    samples = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        page.wait_for_timeout(500)
        samples.append(page.evaluate("window.dynsurf.stats()"))
    f1, t1 = page.evaluate("[window.dynsurf.stats().frames, performance.now()]")
    fps = (f1 - f0) / max((t1 - t0) / 1000.0, 1e-9)
    upd = [s["updateMicros"] for s in samples if s["updateMicros"] > 0]
    batch_frames = max(20, 2000 // count)
    batch = page.evaluate(f"window.dynsurf.measureUpdate({batch_frames})")
    last = samples[-1] if samples else page.evaluate("window.dynsurf.stats()")
    return {
        "count": count,
        "fps": round(fps, 2),
        "frames": int(f1 - f0),
        "update_us": round(sum(upd) / len(upd), 2) if upd else None,
        "batch_update_us": round(batch, 2),
        "batch_frames": batch_frames,
        "draw_calls": last["drawCalls"],
        "gl": ready["gl"],
        "decoder": ready["decoder"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_character_args(ap, "play")
    ap.add_argument("--counts", default="1,10,100")
    ap.add_argument("--seconds", type=float, default=6.0, help="measuring window per count")
    ap.add_argument("--warmup", type=float, default=2.0)
    ap.add_argument("--size", default="800x600", help="window WIDTHxHEIGHT")
    ap.add_argument("--no-shadows", action="store_true")
    ap.add_argument("--gl", choices=sorted(GL_ARGS), default="swiftshader")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    from dynsurf.bundle import read_manifest
    from dynsurf.deploy.site import write_site

    character = character_from_args(args)
    meta = read_manifest(character)
    w, h = (int(x) for x in args.size.lower().split("x"))
    counts = [int(c) for c in args.counts.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        site = Path(tmp) / "site"
        sizes = write_site(character, site)
        with serve_directory(site) as base, sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                                        args=CHROMIUM_ARGS + GL_ARGS[args.gl])
            page = browser.new_page(viewport={"width": w, "height": h})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            for n in counts:
                q = f"?count={n}" + ("&shadows=0" if args.no_shadows else "")
                rows.append(measure(page, base + q, n, args.seconds, args.warmup))
                r = rows[-1]
                print(f"  {n:>4} characters: {r['fps']:6.1f} fps, update {r['update_us']} us, "
                      f"batch {r['batch_update_us']} us/character", flush=True)
            browser.close()
        if errors:
            raise SystemExit(f"page errors: {errors}")
    load = os.getloadavg()
    gl = rows[0]["gl"] if rows else ""
    print(f"\ncharacter {character.name}: {meta['num_vertices']} vertices, latent "
          f"{meta['latent_dim']}, codec {meta['codec']['name']} ({rows[0]['decoder']} decoder); "
          f"window {w}x{h}, shadows {'off' if args.no_shadows else 'on'}")
    print(f"GL: {gl}")
    print(f"machine: {os.cpu_count()} cores, load {load[0]:.1f} (other jobs share the cores)\n")
    print(f"{'characters':>10} {'fps':>7} {'update us':>10} {'batch us':>9} {'draw calls':>10}")
    for r in rows:
        upd = "-" if r["update_us"] is None else f"{r['update_us']:.1f}"
        print(f"{r['count']:>10} {r['fps']:>7.1f} {upd:>10} {r['batch_update_us']:>9.1f} "
              f"{r['draw_calls']:>10}")
    out = {
        "benchmark": "web_fps",
        "character": str(character),
        "num_vertices": meta["num_vertices"],
        "latent_dim": meta["latent_dim"],
        "codec": meta["codec"]["name"],
        "window": [w, h],
        "shadows": not args.no_shadows,
        "gl": gl,
        "gl_mode": args.gl,
        "site_bytes": {"character": sizes.character_bytes, "page": sizes.page_bytes,
                       "vendor": sizes.vendor_bytes, "bundle": sizes.bundle_bytes},
        "load_average": load[0],
        "cpu_count": os.cpu_count(),
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
