"""`dynsurf web CHARACTER -o SITE/`: the static site it writes (files, relative URLs, sizes),
its refusals (dense codecs, existing outputs) and --overwrite, through the real CLI."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dynsurf.bundle import MANIFEST
from dynsurf.cli import app
from dynsurf.errors import DynsurfError

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    """The real entry point in a subprocess (stderr and the exit code as a user sees them)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "src"),
                                                        os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "dynsurf.cli", *args], capture_output=True,
                          text=True, env=env, timeout=120)


@pytest.fixture(scope="module")
def ae_character(low_res_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A character whose codec (the dense autoencoder) cannot be exported."""
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model

    root = tmp_path_factory.mktemp("web-ae")
    cfg = FitConfig(latent_dim=4, epochs=1, device="cpu",
                    options={"optimizer": "adam", "hidden": "16,8"})
    model = train_model(low_res_sample, root / "m", codec_name="ae", config=cfg)
    graph = save_graph(build_graph(open_input(model)).graph, root / "g")
    return build_bundle(model, graph, root / "ae.character")


def _bundle_bytes(character: Path) -> int:
    return int(json.loads((character / MANIFEST).read_text())["sizes"]["total_bytes"])


def test_web_writes_a_self_contained_site(deploy_character: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    r = runner.invoke(app, ["web", str(deploy_character), "-o", str(site)])
    assert r.exit_code == 0, r.output
    assert f"wrote {site}" in r.output and "python3 -m http.server -b 127.0.0.1 -d" in r.output
    for rel in ("index.html", "js/app.js", "js/render.js", "js/ui.js", "js/player.js",
                "js/character.js", "js/script.js", "character/character.json",
                "vendor/three/build/three.module.min.js",
                "vendor/three/examples/jsm/controls/OrbitControls.js",
                "vendor/three/LICENSE", "vendor/three/VERSION", "dynsurf-site.json"):
        assert (site / rel).is_file(), rel
    meta = json.loads((site / "dynsurf-site.json").read_text())
    assert meta["format"] == "dynsurf.site"
    assert meta["codec"] == json.loads((deploy_character / MANIFEST).read_text())[
        "codec"]["name"]
    assert meta["three"] == (site / "vendor/three/VERSION").read_text().strip()
    # nothing is left of the atomic write's temporary folder
    assert [p.name for p in tmp_path.iterdir()] == ["site"]

    # every URL is relative (any static host, offline), "three" comes from the import map
    html = (site / "index.html").read_text()
    imap = json.loads(re.search(r'<script type="importmap">(.*?)</script>', html, re.S)[1])
    assert imap["imports"]["three"] == "./vendor/three/build/three.module.min.js"
    for url in re.findall(r'(?:src|href)="([^"]*)"', html) + list(imap["imports"].values()):
        assert url.startswith(("./", "data:")), url
        if url.startswith("./") and not url.endswith("/"):
            assert (site / url).is_file(), url
    for js in (site / "js").glob("*.js"):
        for spec in re.findall(r'^\s*import[^"\n]*"([^"]+)"', js.read_text(), re.M):
            ok = spec.startswith("./") or spec in ("three",) or spec.startswith("three/addons/")
            assert ok, f"{js.name} imports {spec}"
            if spec.startswith("./"):
                assert (site / "js" / spec).is_file(), f"{js.name} imports missing {spec}"

    # the character's assets: at most 1.5x the bundle's bytes (issue 10's goal)
    character_bytes = sum(p.stat().st_size for p in (site / "character").rglob("*")
                          if p.is_file())
    assert character_bytes <= 1.5 * _bundle_bytes(deploy_character)
    assert meta["bytes"]["character"] == character_bytes


def test_web_refuses_a_dense_codec_naming_the_exportable_ones(ae_character: Path,
                                                              tmp_path: Path) -> None:
    r = _cli("web", str(ae_character), "-o", str(tmp_path / "site"))
    assert r.returncode == 2, r.stderr
    assert "exportable codecs: dynsurf, pca" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "site").exists()
    assert list(tmp_path.iterdir()) == []


def _refused(args: list[str]) -> str:
    """The message of the DynsurfError a CLI call raises (the entry point prints it as one
    line with exit 2; `test_web_refuses_a_dense_codec...` runs that for real)."""
    r = runner.invoke(app, args)
    assert isinstance(r.exception, DynsurfError), (r.exit_code, r.output, r.exception)
    return str(r.exception)


def test_web_overwrite_replaces_only_a_site_it_wrote(pca_character: Path,
                                                     tmp_path: Path) -> None:
    site = tmp_path / "site"
    assert runner.invoke(app, ["web", str(pca_character), "-o", str(site)]).exit_code == 0
    stale = site / "js" / "stale.js"
    stale.write_text("// from an older site\n")

    assert "already exists" in _refused(["web", str(pca_character), "-o",
                                                           str(site)])
    assert stale.is_file()

    r = runner.invoke(app, ["web", str(pca_character), "-o", str(site), "--overwrite"])
    assert r.exit_code == 0, r.output
    assert not stale.exists() and (site / "index.html").is_file()

    # a folder that is not ours is never replaced, not even with --overwrite
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    msg = _refused(["web", str(pca_character), "-o", str(other), "--overwrite"])
    assert "refusing to replace it" in msg and "notes.txt" in msg and str(other) in msg
    assert [p.name for p in other.iterdir()] == ["notes.txt"]
    # nor a file, nor a link to a site
    f = tmp_path / "file.html"
    f.write_text("<p>mine</p>")
    _refused(["web", str(pca_character), "-o", str(f), "--overwrite"])
    assert f.read_text() == "<p>mine</p>"
    link = tmp_path / "link"
    link.symlink_to(site)
    _refused(["web", str(pca_character), "-o", str(link), "--overwrite"])
    assert link.is_symlink() and (site / "index.html").is_file()


def test_web_names_a_missing_character(tmp_path: Path) -> None:
    assert "nope" in _refused(["web", str(tmp_path / "nope"), "-o", str(tmp_path / "site")])
    assert not (tmp_path / "site").exists()


def test_package_data_ships_every_web_file() -> None:
    """`pip install` (not only a checkout) must provide the page, our JS and three.js."""
    import tomllib

    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())
    globs = cfg["tool"]["setuptools"]["package-data"]["dynsurf"]
    pkg = REPO / "src" / "dynsurf"
    shipped = {p for g in globs for p in pkg.glob(g) if p.is_file()}
    web = {p for p in (pkg / "deploy" / "web").rglob("*") if p.is_file()}
    assert web - shipped == set()
    from dynsurf.deploy.site import WEB_DIR, page_files

    assert all((WEB_DIR / f) in shipped for f in page_files())
