"""The web player's first impressions, in Debian's headless Chromium (as test_web_page.py):
the follow camera frames the character in the part of the page the panel leaves free,
waypoints clicked while the camera follows land under the pointer, a bad address shows its
message alone (no stack) and a page without controls, a crowd keeps its members apart, and
the status line reads a loop closing with a blend as the motion it is (one line, the panel
does not jump)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dynsurf.errors import InputError
from dynsurf.values import OUTPUT_FPS
from tests.deploy import test_web_page as _page

pytestmark = pytest.mark.slow

# test_web_page's fixtures: a site of the default codec's character, tabs on it
ui_site = _page.ui_site
open_ui_page = _page.open_ui_page

#: test_web_page's small window (560x420) and index.html's panel: 230 px + 10 px margin
WIDTH, PANEL = 560, 240


def _lead_xy(p: Any) -> np.ndarray:
    return np.asarray(p.js("window.dynsurf.screen([window.dynsurf.crowd().positions[0]])[0]"))


def test_follow_camera_centres_the_character_left_of_the_panel(open_ui_page: Any) -> None:
    """It centred the character in the whole canvas and trailed it by speed x lag: a runner
    ended up under the panel."""
    p = open_ui_page()
    free_centre = (WIDTH - PANEL) / 2
    p.page.locator('button.motion[data-motion="run"]').click()
    p.wait("(s => s.motion === 'run' && s.state === 'play')(window.dynsurf.state())")
    p.page.wait_for_timeout(3000)  # the velocity estimate and the camera settle on the run
    xs = []
    for _ in range(5):
        xs.append(_lead_xy(p)[0])
        p.page.wait_for_timeout(300)
    off = float(np.median(np.abs(np.asarray(xs) - free_centre)))
    assert off < 45, f"a runner drawn at x={np.round(xs)}, the free part's centre is " \
        f"{free_centre:.0f} (the panel starts at {WIDTH - PANEL})"
    p.page.locator("#play").click()  # hold still: the camera settles on the character
    p.page.wait_for_timeout(3000)  # six time constants of the follow (0.5 s)
    x, y = _lead_xy(p)
    assert abs(x - free_centre) < 12, f"character at x={x:.0f}, the free part's centre is " \
        f"{free_centre:.0f} (the canvas centre {WIDTH / 2:.0f} is under the panel's edge)"
    assert 0 < y < 420
    assert p.errors == []


def test_waypoints_land_where_clicked_while_the_camera_follows(open_ui_page: Any) -> None:
    """Clicked while the camera followed a runner, waypoints landed 100-170 px off."""
    p = open_ui_page()
    p.page.locator('button.motion[data-motion="run"]').click()
    p.wait("window.dynsurf.state().motion === 'run'")
    assert p.page.locator("#follow").is_checked()
    p.page.locator("#draw").check()
    canvas = p.page.locator("#view canvas")
    clicks = [(60, 330), (140, 360), (230, 320)]
    for x, y in clicks:
        canvas.click(position={"x": x, "y": y})
        p.page.wait_for_timeout(400)  # frames go by: the character runs on
    p.page.wait_for_timeout(600)
    shown = np.asarray(p.js("window.dynsurf.screen(window.dynsurf.waypoints())"), float)
    assert shown.shape == (3, 2)
    err = np.hypot(*(shown - np.asarray(clicks, float)).T)
    assert err.max() < 3, f"waypoints drawn {np.round(err, 1)} px from their clicks"
    # drawing done: the camera follows again
    before = _lead_xy(p)
    p.page.locator("#draw").uncheck()
    p.page.locator("#go").click()
    p.wait("window.dynsurf.state().following === true")
    p.page.wait_for_timeout(2500)
    after = _lead_xy(p)
    assert abs(after[0] - (WIDTH - PANEL) / 2) < 0.25 * WIDTH, (before, after)
    assert p.errors == []


@pytest.mark.parametrize("query", ["?fps=500", "?fps=0.5"])
def test_a_rate_the_cli_refuses_the_page_refuses(browser: Any, ui_site: tuple[str, Path],
                                                 query: str) -> None:
    """The page clamped `?fps=500` to 240 where `dynsurf play --fps 500` is refused: it now
    refuses it with the CLI's words, the range read from the assets (values.OUTPUT_FPS)."""
    rate = float(query.split("=")[1])
    with pytest.raises(InputError) as cli:
        OUTPUT_FPS.check(rate, "--fps")
    page = browser.new_page()
    try:
        page.goto(ui_site[0] + query)
        why = page.evaluate("window.dynsurf.ready.then(() => 'ready', (e) => e.message)")
        words = str(cli.value).removeprefix("--fps ")  # "must be between 1 and 240, got 500"
        assert why.startswith(f"{query} is refused: fps {words}"), (why, words)
        assert page.locator("#error").is_visible()
    finally:
        page.close()


@pytest.mark.parametrize("query, name", [("?count=abc", "?count=abc"), ("?fps=NaN", "?fps=NaN"),
                                         ("?shadows=x&count=3", "?shadows=x")])
def test_a_bad_address_shows_its_message_only(browser: Any, ui_site: tuple[str, Path],
                                              query: str, name: str) -> None:
    """`?count=abc` showed the JavaScript stack in the page."""
    page = browser.new_page()
    try:
        page.set_viewport_size({"width": 560, "height": 420})
        page.goto(ui_site[0] + query)
        why = page.evaluate("window.dynsurf.ready.then(() => 'ready', (e) => e.message)")
        assert name in why and "not a number" in why
        box = page.locator("#error")
        assert box.is_visible()
        text = box.inner_text()
        assert text.startswith(f"dynsurf: {name} is not a number")
        assert "\n" not in text.strip() and ".js" not in text and " at " not in text
        # a clear state: the controls (which would do nothing) are gone, the box is the page
        assert not page.locator("#panel").is_visible()
        assert not page.locator("#view").is_visible()
    finally:
        page.close()


def test_crowd_members_keep_apart(open_ui_page: Any) -> None:
    """In `?count=10` characters walked through one another."""
    p = open_ui_page("?count=10")
    p.page.locator("#speed").fill("2")  # more ground covered while the test watches
    gap = p.js("window.dynsurf.crowd().gap")
    assert gap > 0
    closest = np.inf
    start = np.asarray(p.js("window.dynsurf.crowd().positions"))
    for _ in range(40):
        pos = np.asarray(p.js("window.dynsurf.crowd().positions"))
        d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
        d[np.arange(len(pos)), np.arange(len(pos))] = np.inf
        closest = min(closest, float(d.min()))
        p.page.wait_for_timeout(250)
    moved = np.hypot(*(pos - start).T)
    assert np.median(moved) > gap, "the crowd hardly moved: nothing tested"
    assert closest >= 0.99 * gap, f"two members {closest:.3f} apart (gap {gap:.3f})"
    assert p.errors == []


def test_status_reads_a_self_loop_as_the_motion(open_ui_page: Any) -> None:
    """A loop closing with a blend showed as a transition, `walk -> walk (blend 50%)`."""
    p = open_ui_page()
    texts = p.js("""async () => {
        const { statusText } = await import("./js/ui.js");
        const f = (state, src, dst, w) => ({ state, motion: src, sourceMotion: src,
                                             targetMotion: dst, blendWeight: w });
        return [statusText(f("blend", "walk", "walk", 0.5), false),
                statusText(f("blend", "walk", "walk", 0.5), true),
                statusText(f("blend", "walk", "run", 0.4), false),
                statusText(f("play", "run", "run", 0), true),
                statusText(null, false)];
    }""")
    assert texts == ["Motion: walk", "Motion: walk · following the path",
                     "Motion: walk → run (blend 40%)", "Motion: run · following the path",
                     "Motion: –"]
    # live: the line stays one line and the panel keeps its height through transitions
    heights, lines = set(), set()
    for motion in ("run", "dance_a", "walk"):
        p.page.locator(f'button.motion[data-motion="{motion}"]').click()
        for _ in range(8):
            heights.add(p.js("document.querySelector('#panel').offsetHeight"))
            lines.add(p.js("document.querySelector('#status').offsetHeight"))
            text = p.page.locator("#status-text").inner_text()
            src_dst = text.removeprefix("Motion: ").split(" (")[0].split(" → ")
            assert len(src_dst) == 1 or src_dst[0] != src_dst[1], text
            p.page.wait_for_timeout(150)
    assert len(heights) == 1, f"the panel's height changed: {sorted(heights)}"
    assert len(lines) == 1 and lines.pop() < 24
    assert p.errors == []


def test_a_site_without_ui_rules_says_so(browser: Any, dynsurf_character: Path,
                                         tmp_path: Path) -> None:
    """The page reads its UI rules (follow camera, circles, path motion, fps range) from
    character.json; a character written without them stops the page with one line saying
    what is missing and how to fix it, instead of running on copied constants."""
    import json

    from dynsurf.deploy.site import write_site
    from tests.deploy.conftest import serve_directory

    old = tmp_path / "old-site"
    write_site(dynsurf_character, old)
    doc = json.loads((old / "character" / "character.json").read_text())
    del doc["ui"]
    (old / "character" / "character.json").write_text(json.dumps(doc))
    with serve_directory(old) as url:
        page = browser.new_page()
        try:
            page.goto(url)
            why = page.evaluate("window.dynsurf.ready.then(() => 'ready', (e) => e.message)")
            assert 'no "ui" rules' in why and "rewrite the site with dynsurf web" in why, why
            text = page.locator("#error").inner_text()
            assert text.startswith('dynsurf: character/character.json: no "ui" rules'), text
            assert not page.locator("#panel").is_visible()
        finally:
            page.close()
