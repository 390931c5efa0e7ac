"""JavaScript update time of the web player, per character per frame (goal: <= 50 us).

The per-frame JavaScript work of the page is `Player.step()` (graph routing, latent blend and
upsampling, root motion) plus, for the skinning codec, `bones(z)` (the K 3x4 matrices uploaded
to the vertex shader); the vertices themselves are skinned on the GPU. This measures exactly
that in headless Chromium (Debian's, through Playwright, no rendering): a player per character
at 30 and at 60 fps output, a different motion requested every two seconds, and a crowd of
100 independent players stepped together (per character cost in a crowd). Timings are batch
means (the browser's clock is coarsened to 100 us without cross-origin isolation), with the
slowest batch to show hitches. For reference, the CPU decode of a whole frame
(`decodeCentred`, what the page never does per frame) is timed too.

Usage: .venv/bin/python benchmarks/web_update.py [--character PATH] [--codec dynsurf]
       [--resolution full|low] [--seconds 20]
Writes benchmarks/results/web_update.json."""

from __future__ import annotations

import argparse
import functools
import http.server
import json
import os
import shutil
import sys
import tempfile
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _character import ROOT, add_character_args, character_from_args  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "web_update.json"
WEB_JS = ROOT / "src" / "dynsurf" / "deploy" / "web" / "js"
GOAL_US = 50.0
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
PAGE = """<!doctype html><meta charset="utf-8"><title>web update benchmark</title>
<script type="module">
import { loadCharacter, decodeCentred } from "./js/character.js";
import { Player } from "./js/player.js";
window.bench = async (fps, seconds, count, batch) => {
  const ch = await loadCharacter("character/");
  const skin = ch.decoder.kind === "skin";
  const bones = skin ? new Float32Array(ch.decoder.numBones * 12) : null;
  const players = [];
  for (let i = 0; i < count; i++) {
    const p = new Player(ch, { fps });
    for (let k = 0; k < i % 97; k++) p.step();  // independent phases
    players.push(p);
  }
  const every = Math.round(2 * fps);
  let sink = 0, frame = 0;
  const tick = () => {
    if (frame % every === every >> 1) {
      for (let i = 0; i < count; i++) {
        players[i].request(ch.motions[(frame / every + i + 1 | 0) % ch.motions.length]);
      }
    }
    for (let i = 0; i < count; i++) {
      const f = players[i].step();
      if (skin) sink += ch.decoder.bones(f.latent, bones)[0];
      else sink += f.latent[0];
    }
    frame++;
  };
  for (let k = 0; k < fps; k++) tick();  // warm-up: JIT, caches
  const frames = Math.round(seconds * fps);
  const batches = [];
  const t0 = performance.now();
  for (let b = 0; b < frames; b += batch) {
    const s = performance.now();
    for (let k = 0; k < batch; k++) tick();
    batches.push((performance.now() - s) * 1000 / (batch * count));
  }
  const total = (performance.now() - t0) * 1000;
  const reps = 50, z = ch.latents.subarray(0, ch.latentDim);
  const d0 = performance.now();
  for (let k = 0; k < reps; k++) sink += decodeCentred(ch, z)[0];
  const decodeUs = (performance.now() - d0) * 1000 / reps;
  const sorted = [...batches].sort((a, b) => a - b);
  return { usPerCharacterFrame: total / (batches.length * batch * count),
           medianBatchUs: sorted[sorted.length >> 1], bestBatchUs: sorted[0],
           worstBatchUs: sorted[sorted.length - 1], decodeCentredUs: decodeUs,
           vertices: ch.numVertices, latentDim: ch.latentDim, decoder: ch.decoder.kind,
           bones: skin ? ch.decoder.numBones : null, sink: Number.isFinite(sink) };
};
window.benchReady = true;
</script>
"""


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:  # noqa: A002
        pass


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_character_args(ap, "measure")
    ap.add_argument("--seconds", type=float, default=20.0, help="output seconds per run")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    from dynsurf.bundle import load_character
    from dynsurf.deploy.web_assets import write_web_character

    char = character_from_args(args)
    ch = load_character(char)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        site = Path(tmp)
        shutil.copytree(WEB_JS, site / "js")
        write_web_character(ch, site / "character")
        (site / "bench.html").write_text(PAGE)
        handler = functools.partial(_QuietHandler, directory=str(site))
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path="/usr/bin/chromium",
                                            args=CHROMIUM_ARGS)
                page = browser.new_page()
                page.goto(f"http://127.0.0.1:{server.server_address[1]}/bench.html")
                page.wait_for_function("window.benchReady === true", timeout=60_000)
                version = browser.version
                for fps, count in ((30.0, 1), (60.0, 1), (60.0, 100)):
                    seconds = args.seconds if count == 1 else max(2.0, args.seconds / 10)
                    r = page.evaluate("([f, s, c, b]) => window.bench(f, s, c, b)",
                                      [fps, seconds, count, 60 if count == 1 else 6])
                    runs.append({"fps": fps, "characters": count, "seconds": seconds, **r})
                browser.close()
        finally:
            server.shutdown()
            server.server_close()
    load = os.getloadavg()[0]
    result = {"character": str(char), "chromium": version, "goal_us": GOAL_US,
              "cpu_cores": os.cpu_count(), "load_average_1min": load, "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    r0 = runs[0]
    print(f"web player JS update per character per frame: {char.name} ({r0['vertices']} "
          f"vertices, d = {r0['latentDim']}, {r0['decoder']}"
          + (f", {r0['bones']} bones" if r0["bones"] else "") + f"), Chromium {version}")
    print("microseconds per character per frame; batches of 60 frames (6 for 100 characters)")
    print(f"{'output fps':>10} {'characters':>10} {'mean':>7} {'median':>7} {'best':>7} "
          f"{'worst':>7} {'goal':>5}")
    for r in runs:
        ok = "ok" if r["usPerCharacterFrame"] <= GOAL_US else "MISS"
        print(f"{r['fps']:10.0f} {r['characters']:10d} {r['usPerCharacterFrame']:7.1f} "
              f"{r['medianBatchUs']:7.1f} {r['bestBatchUs']:7.1f} {r['worstBatchUs']:7.1f} "
              f"{ok:>5}")
    print(f"(reference: CPU decodeCentred of one whole frame {r0['decodeCentredUs']:.0f} us, "
          f"which the page leaves to the GPU); load average {load:.1f} on {os.cpu_count()} "
          f"cores -> {args.out}")


if __name__ == "__main__":
    main()
