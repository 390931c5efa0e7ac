"""The page `dynsurf web` writes, in Debian's headless Chromium (Playwright, software WebGL):
it loads offline with no console errors, plays, its buttons switch motions, ?count=N draws a
crowd, path mode follows clicked waypoints, and a screenshot shows the character lit on the
ground, drawn by the GPU decoder where the CPU decode says it is (both codecs)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from tests.deploy.conftest import serve_directory

pytestmark = pytest.mark.slow

READY_TIMEOUT_MS = 60_000
PANEL_X = 550  # the control panel covers x >= 560 of the 800x600 page


def _serve_site(character: Path, tmp_path_factory: pytest.TempPathFactory
                ) -> Iterator[tuple[str, Path]]:
    from dynsurf.deploy.site import write_site

    out = tmp_path_factory.mktemp("web-page") / "site"
    write_site(character, out)
    with serve_directory(out) as url:
        yield url, character


@pytest.fixture(scope="module")
def site(deploy_character: Path, tmp_path_factory: pytest.TempPathFactory
         ) -> Iterator[tuple[str, Path]]:
    """(base URL, character bundle) of a site written by write_site, served on 127.0.0.1,
    for each exportable codec (what depends on the decoder runs for both)."""
    yield from _serve_site(deploy_character, tmp_path_factory)


@pytest.fixture(scope="module")
def ui_site(dynsurf_character: Path, tmp_path_factory: pytest.TempPathFactory
            ) -> Iterator[tuple[str, Path]]:
    """The same for the default codec only: the controls do not depend on the decoder."""
    yield from _serve_site(dynsurf_character, tmp_path_factory)


class Page:
    """A tab on the site, recording console errors, page errors and foreign requests."""

    def __init__(self, browser: Any, url: str, *, small: bool) -> None:
        self.errors: list[str] = []
        self.external: list[str] = []
        self.page = browser.new_page()
        if small:  # software GL: fewer pixels, quicker frames for tests that only click
            self.page.set_viewport_size({"width": 560, "height": 420})
        host = url.split("//", 1)[1].split("/", 1)[0]
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))

        def record(request: Any) -> None:
            u = request.url
            if not u.startswith(("data:", "blob:")) and u.split("/")[2] != host:
                self.external.append(u)

        self.page.on("request", record)
        self.page.goto(url)
        self.ready = self.page.evaluate(
            f"""Promise.race([window.dynsurf.ready, new Promise((_, rej) =>
                setTimeout(() => rej(new Error('ready timed out')), {READY_TIMEOUT_MS}))])""")

    def js(self, expr: str, arg: Any = None) -> Any:
        return self.page.evaluate(expr, arg)

    def wait(self, expr: str, timeout_ms: int = 30_000) -> None:
        self.page.wait_for_function(expr, timeout=timeout_ms)

    def pixels(self) -> np.ndarray:
        import imageio.v3 as iio

        return np.asarray(iio.imread(self.page.screenshot(), extension=".png")[..., :3])

    def close(self) -> None:
        self.page.close()


def _pages(browser: Any, base: str) -> Iterator[Any]:
    pages: list[Page] = []

    def open_(query: str = "", small: bool = True) -> Page:
        """`small`: a smaller window without shadows (for tests that look at no pixels)."""
        if small:
            query = (query + "&" if query else "?") + "shadows=0"
        p = Page(browser, base + query, small=small)
        pages.append(p)
        return p

    yield open_
    for p in pages:
        p.close()


@pytest.fixture
def open_page(browser: Any, site: tuple[str, Path]) -> Iterator[Any]:
    """Open a tab on `site` (both codecs)."""
    yield from _pages(browser, site[0])


@pytest.fixture
def open_ui_page(browser: Any, ui_site: tuple[str, Path]) -> Iterator[Any]:
    """Open a tab on `ui_site` (the default codec)."""
    yield from _pages(browser, ui_site[0])


def _codec(character: Path) -> str:
    from dynsurf.bundle import read_manifest

    return str(read_manifest(character)["codec"]["name"])


def test_page_loads_offline_and_plays(open_page: Any, site: tuple[str, Path]) -> None:
    p = open_page()
    kind = {"dynsurf": "skin", "pca": "linear"}[_codec(site[1])]
    assert p.ready["decoder"] == kind and p.ready["count"] == 1
    assert p.ready["motions"] == ["walk", "run", "jump", "dance_a"]
    assert p.ready["gl"]  # the WebGL renderer's name, for the benchmarks' reports
    start = p.js("window.dynsurf.state()")
    p.wait("window.dynsurf.stats().frames > 5")
    p.wait(f"Math.hypot(...window.dynsurf.state().position.map((x, i) => x - "
           f"{start['position']}[i])) > 0.05")  # the character walks
    assert p.js("window.dynsurf.state().playing") is True
    assert p.page.locator("#status-text").inner_text().startswith("Motion: walk")
    # the readout averages half a second of frames: on a busy machine it is still "starting"
    p.wait("document.querySelector('#fps').innerText.includes('fps')")
    assert p.errors == [] and p.external == []


def test_motion_buttons_switch_motions(open_ui_page: Any) -> None:
    p = open_ui_page()
    p.page.locator("#speed").fill("2")  # the slider's top speed: transitions come sooner
    assert p.page.locator("#speed-value").inner_text() == "2.00"
    for motion in ("run", "jump", "dance_a", "walk"):
        p.page.locator(f'button.motion[data-motion="{motion}"]').click()
        p.wait(f"(s => s.motion === '{motion}' && s.state === 'play')(window.dynsurf.state())")
        p.wait(f"document.querySelector('#status-text').textContent.includes('{motion}')")
        cls = p.page.locator(f'button.motion[data-motion="{motion}"]').get_attribute("class")
        assert "current" in (cls or "")
    # the mesh colour: the motion's, and during a blend the two mixed in sRGB by the blend
    # weight, as dynsurf.palette.frame_colour (8-bit: viewer_scene.frame_rgb8)
    from dynsurf.view.viewer_scene import frame_rgb8

    colours = {"a": np.array([255.0, 0.0, 0.0]), "b": np.array([30.0, 200.0, 90.0])}
    for state, w in (("play", 0.0), ("blend", 0.25), ("blend", 0.5), ("blend", 1.0)):
        frame = SimpleNamespace(state=state, blend_weight=w, motion="a", source_motion="a",
                                target_motion="b")
        want = np.array(frame_rgb8(frame, colours))
        got = p.js("""async ([state, w]) => {
            const THREE = await import("three");
            const { frameColour } = await import("./js/render.js");
            const f = {state, blendWeight: w, motion: "a", sourceMotion: "a", targetMotion: "b"};
            return frameColour(f, {a: "#ff0000", b: "#1ec85a"}, new THREE.Color()).getHexString();
        }""", [state, w])
        # within 1 of 255 (three.js rounds through linear light); mixing in linear light
        # instead would be off by up to 60
        assert np.abs(np.array(list(bytes.fromhex(got))) - want).max() <= 1, (state, w, got, want)
    # pause stops the player, play resumes it
    p.page.locator("#play").click()
    assert p.js("window.dynsurf.state().playing") is False
    assert p.page.locator("#play").inner_text() == "Play"
    p.page.locator("#play").click()
    assert p.js("window.dynsurf.state().playing") is True
    assert p.errors == []


def test_count_draws_a_crowd(open_ui_page: Any) -> None:
    one = open_ui_page()
    one.wait("window.dynsurf.stats().frames > 2")
    calls_one = one.js("window.dynsurf.stats().drawCalls")
    ten = open_ui_page("?count=10")
    assert ten.ready["count"] == 10
    ten.wait("window.dynsurf.stats().frames > 2")
    s = ten.js("window.dynsurf.stats()")
    assert s["count"] == 10 and s["meshes"] == 10
    # one draw call more per character (no shadow pass in the small windows)
    assert s["drawCalls"] - calls_one == 9
    assert ten.page.locator("#count").input_value() == "10"
    assert one.errors == [] and ten.errors == []


def test_path_mode_follows_clicked_points(open_ui_page: Any) -> None:
    p = open_ui_page()
    p.page.locator("#draw").check()
    canvas = p.page.locator("#view canvas")
    for x, y in ((180, 340), (100, 380)):  # the ground, in front of the character
        canvas.click(position={"x": x, "y": y})
    assert p.js("window.dynsurf.state().following") is False
    p.page.locator("#go").click()
    p.wait("window.dynsurf.state().following === true")
    p.wait("document.querySelector('#status-text').textContent.includes('following the path')")
    assert p.page.locator("#message").inner_text() == ""
    # the points were used up: following again asks for new ones, in the panel
    p.page.locator("#go").click()
    assert "click the ground" in p.page.locator("#message").inner_text()
    canvas.click(position={"x": 200, "y": 350})
    p.page.locator("#go").click()
    assert p.page.locator("#message").inner_text() == ""
    # walk in circles (with a jump on each lap), as `dynsurf play`; a motion button or a
    # second click stops the laps, Reset the following too
    p.page.locator("#circle").click()
    assert p.page.locator("#circle").inner_text() == "Stop circling"
    assert p.js("window.dynsurf.state().following") is True
    p.page.locator('button.motion[data-motion="run"]').click()
    assert p.page.locator("#circle").inner_text() == "Walk in circles"
    p.page.locator("#circle").click()
    assert p.page.locator("#circle").inner_text() == "Stop circling"
    p.page.locator("#circle").click()
    assert p.page.locator("#circle").inner_text() == "Walk in circles"
    p.page.locator("#reset").click()
    assert p.js("window.dynsurf.state().following") is False
    assert p.errors == []


def _still(p: Page, frame: int) -> tuple[np.ndarray, dict[str, Any]]:
    p.js("window.dynsurf.script('walk 1s, run 1s', 30).length")
    proj = p.js(f"window.dynsurf.show({frame})")
    p.page.wait_for_timeout(300)  # a few animation frames of the still
    return p.pixels(), proj


def test_screenshot_shows_the_character_lit_on_the_ground(open_page: Any,
                                                         site: tuple[str, Path],
                                                         tmp_path: Path) -> None:
    import imageio.v3 as iio

    from dynsurf.bundle import load_character
    from dynsurf.view.raster import rasterize

    p = open_page(small=False)
    img, proj = _still(p, 40)
    iio.imwrite(tmp_path / "page.png", img)
    h, w = img.shape[:2]
    assert (proj["width"], proj["height"]) == (w, h)

    # the GPU-decoded silhouette is where the CPU decode (window.dynsurf.vertices' maths),
    # projected by the page's camera, puts it
    faces = load_character(site[1]).faces
    xy = np.asarray(proj["xy"], np.float64).reshape(-1, 2)
    cpu = rasterize(xy, np.asarray(proj["depth"]), faces, w, h, coverage_only=True).mask
    px = img.astype(np.int32)
    gpu = (px.max(-1) - px.min(-1)) >= 60  # the character is coloured, the ground grey
    cpu[:, PANEL_X:] = False
    gpu[:, PANEL_X:] = False
    assert cpu.sum() > 2000, "the character should fill a good part of the view"
    iou = (cpu & gpu).sum() / (cpu | gpu).sum()
    assert iou > 0.9, f"GPU silhouette differs from the CPU decode (IoU {iou:.3f})"

    # lit: the silhouette is shaded (not one flat colour) and unlike the background
    lum = img.astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    inside = lum[cpu & gpu]
    ys, xs = np.nonzero(cpu)
    ground = np.zeros_like(cpu)
    ground[ys.max() + 5:, :PANEL_X] = True  # the floor in front of the feet
    assert np.percentile(inside, 95) - np.percentile(inside, 5) > 25, "flat, unlit silhouette"
    colour_in = img[cpu & gpu].mean(axis=0)
    colour_ground = np.median(img[ground], axis=0)
    assert np.abs(colour_in - colour_ground).max() > 60
    # on the ground: a grid is drawn on the floor (darker lines on the lit floor)
    floor = lum[ground]
    assert (floor < np.median(floor) - 20).mean() > 0.01

    # with a shadow: with ?shadows=0 the same still lacks darker pixels next to the feet
    q = open_page("?shadows=0", small=False)
    flat, _ = _still(q, 40)
    iio.imwrite(tmp_path / "page-no-shadow.png", flat)
    darker = (flat.astype(np.float64) @ np.array([0.299, 0.587, 0.114])) - lum > 25
    darker &= ~cpu
    darker[:, PANEL_X:] = False
    sy, sx = np.nonzero(darker)
    assert len(sy) > 200, "no shadow on the ground"
    height = ys.max() - ys.min()
    assert abs(np.median(sy) - ys.max()) < 0.35 * height, "the shadow is not at the feet"
    assert p.errors == [] and q.errors == []


def test_page_plays_from_a_subfolder(browser: Any, dynsurf_character: Path,
                                     tmp_path: Path) -> None:
    """GitHub Pages serves a project site under /REPO/: every URL must be relative."""
    from dynsurf.deploy.site import write_site

    write_site(dynsurf_character, tmp_path / "user.github.io" / "myrepo")
    with serve_directory(tmp_path / "user.github.io") as base:
        p = Page(browser, base + "myrepo/?shadows=0", small=True)
        try:
            assert p.ready["decoder"] == "skin"
            p.wait("window.dynsurf.stats().frames > 2")
            assert p.errors == [] and p.external == []
        finally:
            p.close()


def test_vertices_refuses_a_frame_that_is_not_one(open_ui_page: Any) -> None:
    """`window.dynsurf.vertices(1.5)` (or "2") threw a TypeError from deep in the maths."""
    p = open_ui_page()
    n = p.js("window.dynsurf.script('walk 10f', null).length")
    assert n == 10 and len(p.js("window.dynsurf.vertices(9)")) > 0
    for bad, shown in (("1.5", "1.5"), ("'2'", "2"), ("NaN", "NaN"), ("10", "10"), ("-1", "-1")):
        msg = p.js(f"(() => {{ try {{ window.dynsurf.vertices({bad}); return null; }} "
                   f"catch (e) {{ return e.message; }} }})()")
        assert msg == f"dynsurf: frame {shown} out of range (the last script has {n})", bad
