"""Fixtures for the viewer tests: a real headless Chromium (Debian's, driven by Playwright)."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",  # WebGL through SwiftShader, without a GPU
    # several viewer tabs at once: keep the ones in the background rendering and updating
    "--disable-background-timer-throttling",
    "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows",
]


def chromium_path() -> str:
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    raise RuntimeError(
        "the viewer tests need a real browser: install Debian's chromium "
        "(apt-get install -y chromium; scripts/test.sh does it when run as root)"
    )


#: the one Chromium of the test session: `browser` is also registered by tests/deploy/conftest.py,
#: and two sync Playwright instances cannot run at once in one thread
_SHARED_BROWSER: list[Any] = []


@pytest.fixture(scope="session")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """A headless Chromium with a fresh profile; missing Chromium is an error, not a skip."""
    if _SHARED_BROWSER:  # already started for another directory's tests: share it
        yield _SHARED_BROWSER[0]
        return
    from playwright.sync_api import sync_playwright

    exe = chromium_path()
    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(profile),
            executable_path=exe,
            headless=True,
            args=CHROMIUM_ARGS,
            viewport={"width": 800, "height": 600},
        )
        _SHARED_BROWSER.append(context)
        try:
            yield context
        finally:
            _SHARED_BROWSER.clear()
            context.close()


@pytest.fixture(scope="session", params=["real", "synthetic"])
def capture_dataset(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest
                    ) -> Path:
    """A small dataset of capture: two 30-frame clips of pdance, root kept; of the real
    capture (skipped without it) or of its synthetic stand-in (tests/synthetic.py)."""
    from dynsurf.data.centre import centre
    from dynsurf.data.dataset import Dataset
    from tests.conftest import load_capture
    from tests.synthetic import synthetic_capture

    load = load_capture if request.param == "real" else synthetic_capture
    path = tmp_path_factory.mktemp("viewer") / "pdance"
    v0, f0 = load("pdance", slice(0, 2))
    with Dataset.build(path, f0, v0.shape[1], fps=30.0) as ds:
        for name, frames in (("spin", slice(0, 30)), ("step", slice(120, 150))):
            v, faces = load("pdance", frames)
            centred, root = centre(v)
            ds.append_motion(name, centred, root, faces=faces)
    return path


def wait_until(cond: Any, timeout: float, what: str, viewer: Any = None) -> None:
    """Poll `cond()` until true; on timeout fail naming `what` (and the viewer's error)."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.1)
    error = getattr(viewer, "error", None)
    raise AssertionError(
        f"timed out after {timeout}s waiting for {what}"
        + (f" (playback stopped by {type(error).__name__}: {error})" if error else "")
    )


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def open_viewer_page(browser: Any, url: str, external: list[str] | None = None) -> Any:
    """A new tab on the viewer, once its 3D canvas and motion readout are up. Requests to
    anything but the viewer's own host are appended to `external`."""
    page = browser.new_page()
    if external is not None:
        host = url.split("//", 1)[1].split("/", 1)[0]

        def record(request: Any) -> None:
            u = request.url
            if not u.startswith(("data:", "blob:")) and host not in u.split("/")[2:3]:
                external.append(u)

        page.on("request", record)
    page.goto(url)
    page.wait_for_selector("canvas", timeout=30_000)
    page.get_by_text("Motion:").first.wait_for(timeout=30_000)
    return page


# where the character is drawn in an 800x600 page: the middle, clear of the floating control
# panel (top right) and the software-WebGL notice (top left)
SCENE_BOX = (200, 170, 460, 600)  # x0, y0, x1, y1


def scene_pixels(page: Any) -> Any:
    """RGB pixels (H, W, 3) uint8 of the scene's middle, from a real screenshot."""
    import imageio.v3 as iio
    import numpy as np

    x0, y0, x1, y1 = SCENE_BOX
    clip = {"x": x0, "y": y0, "width": x1 - x0, "height": y1 - y0}
    return np.asarray(iio.imread(page.screenshot(clip=clip), extension=".png")[..., :3])


def coloured_mask(pixels: Any, min_chroma: int = 60) -> Any:
    """Pixels that are strongly coloured: the shaded mesh (the ground grid is grey)."""
    import numpy as np

    p = pixels.astype(np.int32)
    return (p.max(axis=-1) - p.min(axis=-1)) >= min_chroma


def nearest_palette_colour(pixels: Any, palette: dict[str, Any]) -> dict[str, int]:
    """How many coloured pixels lie nearest (in chromaticity) to each motion's colour."""
    import numpy as np

    mask = coloured_mask(pixels)
    p = pixels[mask].astype(np.float64)
    if len(p) == 0:
        return {m: 0 for m in palette}
    names = list(palette)
    ref = np.array([palette[m] for m in names], dtype=np.float64)
    # chromaticity: shading scales brightness, so compare colours normalised by their sum
    pn = p / p.sum(axis=1, keepdims=True).clip(1)
    rn = ref / ref.sum(axis=1, keepdims=True).clip(1)
    nearest = np.argmin(((pn[:, None, :] - rn[None]) ** 2).sum(-1), axis=1)
    return {m: int((nearest == i).sum()) for i, m in enumerate(names)}


@pytest.fixture(scope="session")
def small_character(tmp_path_factory: pytest.TempPathFactory, low_res_sample: Path) -> Path:
    """A real character bundle: the low-res sample (walk, run, jump, dance_a) compressed by
    the PCA codec (fast to fit), its motion graph, bundled. Built once per session."""
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model

    root = tmp_path_factory.mktemp("viewer-character")
    model = train_model(
        low_res_sample, root / "model", codec_name="pca", config=FitConfig(latent_dim=32)
    )
    save_graph(build_graph(open_input(model)).graph, root / "graph")
    return build_bundle(model, root / "graph", root / "character")
