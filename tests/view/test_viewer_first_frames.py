"""The viewer's first seconds in a real headless Chromium: from the first frame that shows the
character it is framed, lit and coloured as it stays (issue 16: a pale, washed-out figure for
seconds, a jump to a tiny figure at the horizon, then the settled view)."""

from __future__ import annotations

import base64
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dynsurf.view.viewer import Viewer
from dynsurf.view.viewer_source import open_source
from tests.view.conftest import SCENE_BOX, coloured_mask, free_port, scene_pixels, wait_until

pytestmark = pytest.mark.slow

#: the page is recorded at half its 800x600 size
REC_W, REC_H = 400, 300
WINDOW_MS = 4000.0  # the first seconds, from the first frame that draws the character
SETTLED_MS = 2000.0  # the frames after them: what the view settles to

# Installed before the page's own scripts: after every animation frame (at most every 40 ms)
# it copies the WebGL canvas (viser keeps its drawing buffer), composites it over the page
# background with the canvas's CSS opacity as the browser does, and keeps, per frame, the
# strongly coloured pixels' count, bounding box and mean colour (the character: the ground
# grid is grey) and the count in the canvas itself, before compositing.
RECORDER = """
(() => {
  const W = REC_W, H = REC_H, frames = [];
  window.__frames = frames;
  let ctx = null, last = -1e9;
  const canvas = () => {
    let c = null;
    for (const e of document.querySelectorAll("canvas"))
      if (e.width * e.height > (c ? c.width * c.height : 0)) c = e;
    return c && c.clientWidth > 0 ? c : null;
  };
  const composite = (c) => {  // the page as the user sees it, RGB, W x H
    if (ctx === null) {
      const s = document.createElement("canvas"); s.width = W; s.height = H;
      ctx = s.getContext("2d", {willReadFrequently: true});
    }
    const r = c.getBoundingClientRect(), sx = W / innerWidth, sy = H / innerHeight;
    ctx.clearRect(0, 0, W, H);
    ctx.drawImage(c, r.left * sx, r.top * sy, r.width * sx, r.height * sy);
    const d = ctx.getImageData(0, 0, W, H).data;
    let op = 1, bg = null;
    for (let e = c; e; e = e.parentElement) {
      const s = getComputedStyle(e);
      op *= +s.opacity;
      const m = s.backgroundColor.match(/[0-9.]+/g);
      if (bg === null && m && (m.length < 4 || +m[3] > 0)) bg = m.slice(0, 3).map(Number);
    }
    bg = bg || [255, 255, 255];
    const raw = new Uint8Array(W * H), out = new Uint8Array(W * H * 3);
    for (let i = 0, j = 0; i < W * H; i++, j += 4) {
      const a = (d[j + 3] / 255) * op;
      raw[i] = d[j + 3] > 128 && Math.max(d[j], d[j + 1], d[j + 2])
        - Math.min(d[j], d[j + 1], d[j + 2]) >= 60 ? 1 : 0;
      for (let k = 0; k < 3; k++) out[3 * i + k] = Math.round(d[j + k] * a + bg[k] * (1 - a));
    }
    return {op, raw, out};
  };
  const record = () => {
    const c = canvas(), t = performance.now();
    if (c === null || t - last < 40 || frames.length > 3000) return;
    last = t;
    const {op, raw, out} = composite(c);
    let n = 0, nRaw = 0, x0 = W, y0 = H, x1 = -1, y1 = -1;
    const sum = [0, 0, 0];
    for (let i = 0; i < W * H; i++) {
      nRaw += raw[i];
      const p = out.subarray(3 * i, 3 * i + 3);
      if (Math.max(p[0], p[1], p[2]) - Math.min(p[0], p[1], p[2]) < 60) continue;
      const x = i % W, y = (i - x) / W;
      n++; sum[0] += p[0]; sum[1] += p[1]; sum[2] += p[2];
      x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y);
    }
    frames.push({t, op, n, nRaw, box: [x0, y0, x1, y1], mean: sum.map((v) => v / Math.max(n, 1))});
  };
  window.__composite = () => {  // the page now, base64 RGB
    const out = composite(canvas()).out;
    let s = "";
    for (let i = 0; i < out.length; i += 8192)
      s += String.fromCharCode.apply(null, out.subarray(i, i + 8192));
    return btoa(s);
  };
  const raf = window.requestAnimationFrame.bind(window);
  window.requestAnimationFrame = (cb) => raf((ts) => { cb(ts); record(); });
})();
""".replace("REC_W", str(REC_W)).replace("REC_H", str(REC_H))

MIN_PIXELS = 150  # a character at half resolution covers about 1,000 pixels


def _since_character(frames: list[dict[str, Any]]) -> float:
    """Page time (ms) since the canvas first drew the character, or -1 before."""
    drawn = [f["t"] for f in frames if f["nRaw"] >= MIN_PIXELS]
    return frames[-1]["t"] - drawn[0] if drawn else -1.0


def _centre(box: list[int]) -> np.ndarray:
    return np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])


def test_first_seconds_show_the_framed_lit_character(browser: Any, small_character: Path
                                                     ) -> None:
    with Viewer(open_source(small_character), port=free_port()) as v:
        page = browser.new_page()
        try:
            page.add_init_script(script=RECORDER)
            page.goto(v.url)

            def recorded() -> bool:
                frames = page.evaluate("window.__frames")
                return bool(frames) and _since_character(frames) >= WINDOW_MS + SETTLED_MS

            wait_until(recorded, 120, "6 s of frames after the character is first drawn", v)
            frames = page.evaluate("window.__frames")
            t0 = next(f["t"] for f in frames if f["nRaw"] >= MIN_PIXELS)
            first = [f for f in frames if t0 <= f["t"] < t0 + WINDOW_MS]
            settled = [f for f in frames if f["t"] >= t0 + WINDOW_MS]
            assert len(first) >= 3 and len(settled) >= 2, (len(first), len(settled))

            n_ref = np.median([f["n"] for f in settled])
            h_ref = np.median([f["box"][3] - f["box"][1] for f in settled])
            c_ref = np.median([_centre(f["box"]) for f in settled], axis=0)
            colour_ref = np.median([f["mean"] for f in settled], axis=0)

            # every frame of the first seconds already looks like the settled view
            for f in first:
                at = f"{f['t'] - t0:.0f} ms after the character was first drawn: {f}"
                assert f["op"] == 1.0, "the canvas is faded: " + at
                assert f["n"] >= 0.5 * n_ref, "the character is washed out or tiny: " + at
                h = f["box"][3] - f["box"][1]
                assert 0.8 * h_ref <= h <= 1.25 * h_ref, f"height {h} vs {h_ref}: " + at
                off = np.abs(_centre(f["box"]) - c_ref) / [REC_W, REC_H]
                assert (off < 0.1).all(), f"moved by {off} of the view: " + at
                dc = np.abs(np.array(f["mean"]) - colour_ref)
                assert (dc < 30).all(), f"colour {f['mean']} vs {colour_ref}: " + at

            # the settled view: the character large, opaque, coloured
            assert min(f["n"] for f in settled) >= 0.8 * min(f["nRaw"] for f in settled)
            assert h_ref > 0.2 * REC_H, h_ref  # framed: a fifth of the view's height or more
            assert colour_ref[2] - colour_ref[0] > 80, colour_ref  # walk's blue, not white

            # the recorder sees what the page shows: the paused frame, recorded and screenshot
            v.playing = False
            wait_until(lambda: v.stats.fps == 0.0, 5, "playback to stop", v)
            page.wait_for_timeout(1000)
            rec = np.frombuffer(base64.b64decode(page.evaluate("window.__composite()")),
                                np.uint8).reshape(REC_H, REC_W, 3)
            x0, y0, x1, y1 = (c // 2 for c in SCENE_BOX)
            rec_mask = coloured_mask(rec[y0:y1, x0:x1])
            shot = scene_pixels(page)[::2, ::2]  # the same box, at the same resolution
            shot_mask = coloured_mask(shot)
            iou = (rec_mask & shot_mask).sum() / max((rec_mask | shot_mask).sum(), 1)
            assert rec_mask.sum() > MIN_PIXELS and iou > 0.7, (rec_mask.sum(), iou)
            diff = rec[y0:y1, x0:x1][rec_mask].mean(0) - shot[shot_mask].mean(0)
            assert (np.abs(diff) < 15).all(), diff
        finally:
            page.close()


def test_the_root_travels_as_the_node_position_and_the_pose_as_vertices(small_character: Path
                                                                         ) -> None:
    """What keeps the framing steady (no browser): the browser applies node positions in the
    frame they arrive and new vertices later, so the character's travel must be in node
    positions only (its own and /world's), the vertices staying around the root."""
    v = Viewer(open_source(small_character), port=free_port())  # not started: stepped here
    try:
        up = v.ground.up
        for _ in range(60):  # two seconds of walk: the root has travelled
            frame = v.advance()
        root = np.asarray(v.mesh.position, dtype=np.float64)
        assert np.linalg.norm(root) > 0.5 * v.ground.size and root[up] == 0.0, root
        world = root + np.asarray(v.mesh.vertices, dtype=np.float64)
        np.testing.assert_allclose(world, frame.vertices, atol=1e-4)
        local = np.delete(np.asarray(v.mesh.vertices).mean(axis=0), up)
        assert np.linalg.norm(local) < 0.5 * v.ground.size, local
        # and the view follows the root: /world is shifted back by (nearly) the same amount
        np.testing.assert_allclose(-np.asarray(v.world.position), v._offset, atol=1e-6)
        assert np.linalg.norm(v._offset - root) < 0.5 * v.ground.size
    finally:
        v.stop()
