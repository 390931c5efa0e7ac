"""The viewer driving a real character's Player, in a real headless Chromium."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from dynsurf.view.viewer import READOUT_PERIOD_S, Viewer
from dynsurf.view.viewer_source import PlayerSource, open_source
from tests.view.conftest import (
    free_port,
    nearest_palette_colour,
    open_viewer_page,
    scene_pixels,
    wait_until,
)

pytestmark = pytest.mark.slow


def test_character_in_the_browser(browser, small_character: Path) -> None:
    source = open_source(small_character)
    assert isinstance(source, PlayerSource)
    assert source.motions == ["walk", "run", "jump", "dance_a"]
    with Viewer(source, port=free_port()) as v:
        page = open_viewer_page(browser, v.url)
        other = None
        try:
            # drawn, in the walk colour
            def mostly(motion: str) -> bool:
                c = nearest_palette_colour(scene_pixels(page), v.colours)
                rest = max(n for m, n in c.items() if m != motion)
                return c[motion] > 400 and c[motion] > 4 * max(rest, 1)

            wait_until(lambda: mostly("walk"), 20, "walk drawn in its colour", v)

            # a motion button: the Player blends into run; colours mix by the blend weight
            shown_before = v.stats.frames
            page.get_by_role("button", name="run", exact=True).click()
            wait_until(lambda: v.current_motion == "run", 10, "the Player to reach run", v)
            page.get_by_text("Motion: run").first.wait_for(timeout=10_000)
            since = list(v.history)[-(v.stats.frames - shown_before) :]  # frames since the click
            blends = [h for h in since if h[0] == "blend"]
            assert blends, "the switch to run played no blend frames"
            walk, run = v.colours["walk"], v.colours["run"]
            for _state, src, tgt, w, colour in blends:
                if (src, tgt) == ("walk", "run"):
                    np.testing.assert_allclose(colour, (1 - w) * walk + w * run, atol=1.0)
            wait_until(lambda: mostly("run") or v.current_motion != "run", 10, "run's colour", v)

            # every browser sees the one shared character: paused in one, paused in another
            page.get_by_role("button", name="Pause").click()
            wait_until(lambda: not v.playing, 5, "pause", v)
            time.sleep(2 * READOUT_PERIOD_S)  # the readout settles on the paused frame
            status = v.status_text.content.replace("**", "")
            other = open_viewer_page(browser, v.url)
            other.get_by_text(status).first.wait_for(timeout=10_000)
            other.get_by_role("button", name="Play").wait_for(timeout=10_000)
            other.close()  # a second software-rendered tab only slows the rest down
            other = None
            page.bring_to_front()
            page.get_by_role("button", name="Play").click()
            wait_until(lambda: v.playing, 5, "play", v)

            # path mode: round and round a circle, in walk
            page.get_by_role("button", name="Walk in circles").click()
            wait_until(lambda: source.following, 10, "the Player to follow the circle", v)
            wait_until(lambda: v.circle_button.label == "Stop circling", 5, "circling label", v)
            page.get_by_role("button", name="Stop circling").wait_for(timeout=10_000)
            start = source.player.position.copy()
            time.sleep(1.5)
            assert np.linalg.norm(source.player.position - start) > 0.3  # it travels

            # clicked waypoints: two clicks on the ground in front of the character land on
            # the ground near it (rays from the browser's camera, mapped through the follow)
            page.get_by_role("button", name="Stop circling").click()
            page.get_by_role("checkbox", name="Click ground to add points").check()
            wait_until(lambda: v.draw_checkbox.value, 5, "path drawing mode", v)
            here = v.ground.to_ground(source.player.position)
            for x, y in ((330, 520), (250, 480)):
                page.mouse.click(x, y)
                time.sleep(0.3)
            wait_until(lambda: len(v.clicked_points) == 2, 10, "two ground clicks", v)
            dist = np.linalg.norm(v.clicked_points - here, axis=1)
            assert (dist < 6 * v.ground.size).all(), (v.clicked_points, here)
            page.get_by_role("button", name="Follow clicked points").click()
            wait_until(lambda: source.following and len(v.clicked_points) == 0, 10,
                       "following the clicked points", v)
            assert v.stats.fps > 20, v.stats
            assert v.error is None
        finally:
            page.close()
            if other is not None:
                other.close()
