"""Steering on the page `dynsurf web` writes (web/js/controls.js), in headless Chromium:
synthetic WASD / arrow key events and a synthetic gamepad (navigator.getGamepads overridden in
an init script, `gamepadconnected` fired) steer the lead character the requested way relative
to the camera; `window.dynsurf.steer` drives it; a character without families says so."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.deploy.conftest import serve_directory

pytestmark = pytest.mark.slow

READY_TIMEOUT_MS = 60_000

#: a fake gamepad whose left stick reads window.padAxes (set by the test)
GAMEPAD_INIT = """
window.padAxes = [0, 0];
const pad = () => ({ id: "synthetic pad", index: 0, connected: true, mapping: "standard",
                     axes: [...window.padAxes, 0, 0], buttons: [], timestamp: performance.now() });
navigator.getGamepads = () => [pad(), null, null, null];
window.connectPad = () => {
    const e = new Event("gamepadconnected");
    Object.defineProperty(e, "gamepad", { value: pad() });
    window.dispatchEvent(e);
};
"""


@pytest.fixture(scope="module")
def steer_site(dynsurf_character: Path, tmp_path_factory: pytest.TempPathFactory
               ) -> Iterator[str]:
    """Base URL holding `site/`, the site of the sample character (families: walk + run),
    and `plain/`, the same site with the families taken out of its character.json."""
    from dynsurf.deploy.site import write_site

    root = tmp_path_factory.mktemp("web-steer-page")
    write_site(dynsurf_character, root / "site")
    write_site(dynsurf_character, root / "plain")
    manifest = root / "plain" / "character" / "character.json"
    doc = json.loads(manifest.read_text())
    assert doc["families"]
    doc["families"], doc["rest_motion"] = [], None
    del doc["arrays"]["family_phase"]
    manifest.write_text(json.dumps(doc))
    with serve_directory(root) as url:
        yield url


@pytest.fixture
def open_steer_page(browser: Any, steer_site: str) -> Iterator[Any]:
    pages: list[Any] = []

    def open_(path: str = "site/", init: str | None = None) -> Any:
        page = browser.new_page()
        page.set_viewport_size({"width": 560, "height": 420})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("console", lambda m: m.type == "error" and errors.append(m.text))
        if init:
            page.add_init_script(init)
        page.goto(steer_site + path + "?shadows=0")
        page.evaluate(f"""Promise.race([window.dynsurf.ready, new Promise((_, rej) =>
            setTimeout(() => rej(new Error('ready timed out')), {READY_TIMEOUT_MS}))])""")
        page.errors = errors
        pages.append(page)
        return page

    yield open_
    for p in pages:
        p.close()


def _heading_near(page: Any, offset: float, tol: float = 10.0) -> str:
    """A JS condition: the lead travels within `tol` degrees of the view heading + offset."""
    return f"""(() => {{ const s = window.dynsurf.steerState();
        const d = ((s.heading - s.viewHeading - ({offset}) + 540) % 360) - 180;
        return s.steering && Math.abs(d) < {tol}; }})()"""


def _moved(page: Any, seconds: float) -> tuple[float, float]:
    """Ground displacement (h1, h2) of the lead over `seconds` of page time, with the view
    heading's direction as a reference: returns (along the view, to the view's left)."""
    import math

    a = page.evaluate("window.dynsurf.state().position")
    page.wait_for_timeout(int(seconds * 1000))
    b = page.evaluate("window.dynsurf.state().position")
    view = math.radians(page.evaluate("window.dynsurf.steerState().viewHeading"))
    dx, dy = b[0] - a[0], -(b[2] - a[2])  # y-up sample: h1 = x, h2 = -z
    return (dx * math.cos(view) + dy * math.sin(view), -dx * math.sin(view) + dy * math.cos(view))


def test_keys_steer_relative_to_the_view(open_steer_page: Any) -> None:
    page = open_steer_page()
    assert page.evaluate("window.dynsurf.steerState().steering") is False
    page.keyboard.down("w")
    page.wait_for_function(_heading_near(page, 0.0), timeout=60_000)
    ahead, left = _moved(page, 1.0)
    assert ahead > 0.3 and abs(left) < 0.5 * ahead, (ahead, left)
    state = page.evaluate("window.dynsurf.steerState()")
    assert state["family"] == "locomotion" and state["controls"]["source"] == "keys"
    walk = state["controls"]["sent"][0]
    page.keyboard.up("w")
    page.keyboard.down("Shift")
    page.keyboard.down("ArrowLeft")  # to the left of the view, running
    page.wait_for_function(_heading_near(page, 90.0), timeout=60_000)
    run = page.evaluate("window.dynsurf.steerState().controls.sent[0]")
    assert run > 1.5 * walk
    ahead, left = _moved(page, 1.0)
    assert left > 0.3 and abs(ahead) < 0.5 * left, (ahead, left)
    page.keyboard.up("ArrowLeft")
    page.keyboard.up("Shift")
    page.wait_for_function("window.dynsurf.steerState().controls.sent === 'stop'")
    assert page.errors == []


def test_gamepad_left_stick_steers(open_steer_page: Any) -> None:
    page = open_steer_page(init=GAMEPAD_INIT)
    page.evaluate("window.connectPad()")
    assert "gamepad connected: synthetic pad" in page.locator("#message").inner_text()
    page.evaluate("window.padAxes = [1, 0]")  # full right
    page.wait_for_function(_heading_near(page, -90.0), timeout=60_000)
    state = page.evaluate("window.dynsurf.steerState()")
    assert state["controls"]["source"] == "gamepad"
    full = state["controls"]["sent"][0]
    ahead, left = _moved(page, 1.0)
    assert -left > 0.3 and abs(ahead) < 0.5 * -left, (ahead, left)
    page.evaluate("window.padAxes = [0, -0.5]")  # half forward: slower, ahead
    page.wait_for_function(_heading_near(page, 0.0), timeout=60_000)
    half = page.evaluate("window.dynsurf.steerState().controls.sent[0]")
    assert half < full
    page.evaluate("window.padAxes = [0.05, -0.05]")  # inside the dead zone: let go
    page.wait_for_function("window.dynsurf.steerState().controls.sent === 'stop'")
    assert page.errors == []


def test_api_steer_and_no_families(open_steer_page: Any) -> None:
    page = open_steer_page()
    page.evaluate("window.dynsurf.steer(2.0, window.dynsurf.steerState().viewHeading + 45)")
    page.wait_for_function(_heading_near(page, 45.0), timeout=60_000)
    assert page.evaluate("window.dynsurf.steerState().family") == "locomotion"
    plain = open_steer_page("plain/")
    msg = plain.evaluate("""() => { try { window.dynsurf.steer(1, 0); return null; }
                                    catch (e) { return e.message; } }""")
    assert msg is not None and "no motion family" in msg
    plain.keyboard.down("w")
    plain.wait_for_function(
        "document.querySelector('#message').textContent.startsWith('no families')")
    plain.keyboard.up("w")
    assert plain.evaluate("window.dynsurf.steerState().steering") is False
    assert plain.errors == []


def test_panel_says_how_to_steer(open_steer_page: Any) -> None:
    page = open_steer_page()
    assert "W A S D" in page.locator("#steer-help").inner_text()
    plain = open_steer_page("plain/")
    assert plain.locator("#steer-help").inner_text().startswith("no families")
