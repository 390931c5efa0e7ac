"""Shared fixtures for the deploy tests (glTF export, web player): small real characters built
once per session from the low-res sample (walk, run, jump, dance_a), one per exportable codec,
through the library calls the CLI uses (`dynsurf train`, `dynsurf graph`, `dynsurf bundle`)."""

from __future__ import annotations

import contextlib
import functools
import http.server
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

#: codec name -> FitConfig arguments: small and fast, but the real fitting code
DEPLOY_CODECS: dict[str, dict[str, object]] = {
    "dynsurf": {"latent_dim": 24, "epochs": 3, "seed": 0,
                "options": {"bones": 16, "fit_frames": 96, "target": 0}},
    "pca": {"latent_dim": 24, "seed": 0},
}


def _build_character(low_res_sample: Path, root: Path, codec: str) -> Path:
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model

    model = train_model(low_res_sample, root / "model", codec_name=codec,
                        config=FitConfig(**DEPLOY_CODECS[codec]))  # type: ignore[arg-type]
    graph = save_graph(build_graph(open_input(model)).graph, root / "graph")
    return build_bundle(model, graph, root / f"{codec}.character")


@pytest.fixture(scope="session")
def dynsurf_character(low_res_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Character bundle of the low-res sample with the default (skinning) codec."""
    return _build_character(low_res_sample, tmp_path_factory.mktemp("deploy-dynsurf"), "dynsurf")


@pytest.fixture(scope="session")
def pca_character(low_res_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Character bundle of the low-res sample with the PCA codec."""
    return _build_character(low_res_sample, tmp_path_factory.mktemp("deploy-pca"), "pca")


@pytest.fixture(scope="session", params=sorted(DEPLOY_CODECS))
def deploy_character(request: pytest.FixtureRequest) -> Path:
    """Each exportable codec's character in turn (parametrised: dynsurf, pca)."""
    return request.getfixturevalue(f"{request.param}_character")


# ---------------------------------------------------------------------------- browser + server
# the viewer tests' headless Chromium (Debian's, through Playwright), shared here
from tests.view.conftest import browser  # noqa: E402, F401


@contextlib.contextmanager
def serve_directory(directory: Path) -> Iterator[str]:
    """Serve `directory` over HTTP on 127.0.0.1 (a thread); yields the base URL ending in /."""
    handler = functools.partial(_QuietHandler, directory=str(directory))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:  # noqa: A002
        pass


#: where the web player's ES modules live in the package
WEB_JS = Path(__file__).resolve().parents[2] / "src" / "dynsurf" / "deploy" / "web" / "js"

#: a bare page that loads only the player modules (no three.js, no rendering)
_MODULE_PAGE = """<!doctype html><meta charset="utf-8"><title>dynsurf modules</title>
<script type="module">
import * as characterJs from "./js/character.js";
window.dynsurfModules = { character: characterJs };
for (const name of ["player", "script"]) {
  try { window.dynsurfModules[name] = await import(`./js/${name}.js`); } catch (e) {}
}
window.dynsurfModulesReady = true;
</script>
"""


def write_module_site(character: Path, out: Path) -> Path:
    """A test site: `out/js/` (the package's modules), `out/character/` (the web assets of the
    bundle `character`) and `out/modules.html`, which exposes the modules as
    `window.dynsurfModules` once `window.dynsurfModulesReady`."""
    import shutil

    from dynsurf.bundle import load_character
    from dynsurf.deploy.web_assets import write_web_character

    out.mkdir(parents=True, exist_ok=True)
    shutil.copytree(WEB_JS, out / "js", dirs_exist_ok=True)
    write_web_character(load_character(character), out / "character")
    (out / "modules.html").write_text(_MODULE_PAGE)
    return out
