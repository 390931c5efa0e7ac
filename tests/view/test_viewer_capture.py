"""The viewer in a real headless Chromium, showing raw capture (a dataset of real pdance data)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from dynsurf.view.viewer import Viewer
from dynsurf.view.viewer_source import CaptureSource, open_source
from tests.view.conftest import (
    SCENE_BOX,
    coloured_mask,
    free_port,
    nearest_palette_colour,
    open_viewer_page,
    scene_pixels,
    wait_until,
)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def capture_viewer(capture_dataset: Path):
    viewer = Viewer(open_source(capture_dataset), port=free_port()).start()
    yield viewer
    viewer.stop()


def test_capture_source_loops_and_cuts(capture_dataset: Path) -> None:
    from dynsurf.data.dataset import Dataset

    ds = Dataset.open(capture_dataset)
    src = CaptureSource(ds)
    assert src.motions == ["spin", "step"]
    frames = [src.step() for _ in range(31)]
    seq = ds.motion("spin")
    # root motion is put back: frame 0 is the captured frame 0 exactly
    np.testing.assert_allclose(frames[0].vertices, seq.captured()[0], atol=1e-5)
    assert frames[30].node == 0  # 30-frame clip loops
    src.request("step")
    f = src.step()
    assert (f.motion, f.node) == ("step", ds.frame_offsets()["step"])
    with pytest.raises(ValueError, match="unknown motion"):
        src.request("nope")


def test_browser_draws_mesh_and_button_switches_motion(browser, capture_viewer: Viewer) -> None:
    v = capture_viewer
    buttons = v.motion_buttons
    assert list(buttons) == ["spin", "step"]
    external: list[str] = []
    page = open_viewer_page(browser, v.url, external)
    try:
        # the scene box must not overlap the GUI (else button colours would count as mesh)
        for b in page.get_by_role("button").all():
            box = b.bounding_box()
            if box:
                assert box["x"] >= SCENE_BOX[2] or box["y"] + box["height"] <= SCENE_BOX[1]
        wait_until(lambda: coloured_mask(scene_pixels(page)).sum() > 800, 20, "mesh pixels", v)
        before = scene_pixels(page)
        counts = nearest_palette_colour(before, v.colours)
        assert counts["spin"] > 5 * max(counts["step"], 1), counts

        page.get_by_role("button", name="step", exact=True).click()
        wait_until(lambda: v.current_motion == "step", 10, "server-side motion change")
        page.get_by_text("Motion: step").first.wait_for(timeout=10_000)

        def recoloured() -> bool:
            c = nearest_palette_colour(scene_pixels(page), v.colours)
            return c["step"] > 5 * max(c["spin"], 1) and c["step"] > 800

        wait_until(recoloured, 10, "mesh drawn in the new motion's colour")
        # it animates: two screenshots a fraction of a second apart differ inside the mesh
        a = scene_pixels(page)
        time.sleep(0.4)
        b = scene_pixels(page)
        assert (np.abs(a.astype(int) - b.astype(int)).max(axis=-1) > 30).sum() > 100
        assert v.stats.fps > 20, v.stats
        assert external == [], f"the page fetched from outside the viewer: {external[:5]}"

        page.get_by_role("button", name="Pause").click()
        wait_until(lambda: not v.playing, 5, "pause")
        n = v.stats.frames
        time.sleep(0.5)
        assert v.stats.frames == n
        page.get_by_role("button", name="Play").click()
        wait_until(lambda: v.stats.frames > n + 5, 5, "playing again")
    finally:
        page.close()


def test_play_command_serves_and_stops_on_ctrl_c(capture_dataset: Path) -> None:
    port = free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "dynsurf.cli", "play", str(capture_dataset), "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        hint = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}" in first, first
        assert f"ssh -L {port}:localhost:{port}" in hint, hint
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read().lower()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_play_command_rejects_what_it_cannot_show(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    r = subprocess.run(
        [sys.executable, "-m", "dynsurf.cli", "play", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert str(tmp_path) in r.stderr and "character bundle" in r.stderr


def test_speed_scales_the_clock_not_the_display_rate(capture_dataset: Path) -> None:
    src = open_source(capture_dataset)
    with Viewer(src, port=free_port()) as v:
        for speed in (2.0, 0.5):
            v.speed = speed
            time.sleep(0.3)
            shown0, stepped0, t0 = v.stats.frames, src.frames_played, time.perf_counter()
            time.sleep(1.5)
            dt = time.perf_counter() - t0
            shown = (v.stats.frames - shown0) / dt
            stepped = (src.frames_played - stepped0) / dt
            # the source's clock runs at speed x its fps; at most 30 frames/s are sent
            assert stepped == pytest.approx(speed * src.fps, rel=0.25), (speed, stepped)
            assert shown == pytest.approx(min(speed, 1.0) * v.display_fps, rel=0.25), shown
        v._reset()
        assert v.current_motion == "spin"
        assert v.error is None
