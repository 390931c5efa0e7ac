"""`dynsurf web CHARACTER -o SITE/`: a static web page that plays a character offline.

The site is a plain folder that any static file host serves (`python -m http.server`, GitHub
Pages); every URL in it is relative and the page imports three.js through an import map, so
nothing is fetched from anywhere else::

    SITE/index.html                  the page (UI, styles, the import map for "three")
    SITE/js/*.js                     our ES modules: app/render/ui (the page) and the Player port
    SITE/vendor/three/...            the vendored three.js the page imports (MIT, LICENSE kept)
    SITE/character/                  the character's assets (`write_web_character`)
    SITE/dynsurf-site.json           what wrote the site (so --overwrite replaces only a site)

The site is written atomically (built beside SITE, renamed into place) and `overwrite`
replaces only a folder that carries our `dynsurf-site.json`."""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from dynsurf.artifacts import SITE
from dynsurf.atomic import atomic_dir, atomic_write_json, prepare_output, replaceable
from dynsurf.deploy import check_outside_bundle
from dynsurf.errors import InputError

SITE_FORMAT = SITE.format
SITE_VERSION = SITE.version
SITE_MARKER = SITE.manifest
#: what `overwrite` may replace: a folder holding only what `write_site` writes, marker included
SITE_KIND = replaceable(SITE)

#: the page's own files, shipped as package data beside this module
WEB_DIR = Path(__file__).resolve().parent / "web"
#: vendored files the page imports (the GLB tests use the rest of vendor/three)
VENDOR_FILES = (
    "vendor/three/build/three.module.min.js",
    "vendor/three/examples/jsm/controls/OrbitControls.js",
    "vendor/three/LICENSE",
    "vendor/three/VERSION",
)


@dataclass(frozen=True)
class SiteSizes:
    """Bytes of a written site, by part."""

    character_bytes: int  # SITE/character/
    page_bytes: int  # index.html + js/ (ours)
    vendor_bytes: int  # vendor/ (three.js)
    bundle_bytes: int  # the character bundle it was made from

    @property
    def character_ratio(self) -> float:
        """Character assets over the bundle's bytes (the goal is <= 1.5)."""
        return self.character_bytes / max(self.bundle_bytes, 1)


def _dir_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def page_files() -> list[str]:
    """The page's files (relative to WEB_DIR) that every site gets: index.html, js/*.js and
    the vendored modules it imports."""
    if not (WEB_DIR / "index.html").is_file():
        raise InputError("the web page files are missing from this installation (reinstall "
                         "dynsurf: they ship as package data)", path=WEB_DIR)
    js = sorted(p.relative_to(WEB_DIR).as_posix() for p in (WEB_DIR / "js").glob("*.js"))
    missing = [f for f in VENDOR_FILES if not (WEB_DIR / f).is_file()]
    if missing:
        raise InputError(f"vendored three.js is missing ({missing[0]}); run "
                         "scripts/vendor_js.sh", path=WEB_DIR)
    return ["index.html", *js, *VENDOR_FILES]


def read_site_marker(path: Path) -> dict[str, object]:
    """The `dynsurf-site.json` of a site `write_site` wrote ({} if there is none)."""
    try:
        meta = json.loads((path / SITE_MARKER).read_text())
    except (OSError, ValueError):
        return {}
    return meta if isinstance(meta, dict) and meta.get("format") == SITE_FORMAT else {}


def write_site(character: str | Path, out: str | Path, *, overwrite: bool = False,
               note: dict[str, object] | None = None) -> SiteSizes:
    """Write the static web player for `character` (a bundle directory) into `out`.

    Refuses a codec that cannot be exported (`NotExportableError`, naming the codecs that
    can), an existing `out` without `overwrite`, and with `overwrite` anything at `out` that
    is not a site this function wrote. `note` is recorded in the site's marker (the demo
    records which character the site was made from)."""
    from dynsurf.bundle import load_character
    from dynsurf.codec.structure import decoder_structure
    from dynsurf.deploy.web_assets import write_web_character
    from dynsurf.version import __version__

    character, out = Path(character), Path(out)
    check_outside_bundle(out, character)
    prepare_output(out, overwrite=overwrite, kind=SITE_KIND)  # before loading anything
    files = page_files()
    ch = load_character(character)
    decoder_structure(ch.codec)  # NotExportableError (a DynsurfError) before any writing
    with atomic_dir(out, overwrite=overwrite, kind=SITE_KIND) as tmp:
        for rel in files:
            dst = tmp / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(WEB_DIR / rel, dst)
        write_web_character(ch, tmp / "character")
        sizes = SiteSizes(
            character_bytes=_dir_bytes(tmp / "character"),
            page_bytes=sum((tmp / f).stat().st_size for f in files
                           if not f.startswith("vendor/")),
            vendor_bytes=_dir_bytes(tmp / "vendor"),
            bundle_bytes=int(ch.meta.sizes.get("total_bytes") or 0),
        )
        atomic_write_json(tmp / SITE_MARKER, {
            "format": SITE_FORMAT,
            "version": SITE_VERSION,
            "written_by": f"dynsurf {__version__}",
            "character": ch.meta.name,
            "codec": ch.meta.codec_name,
            "three": (WEB_DIR / "vendor/three/VERSION").read_text().strip(),
            "bytes": {"character": sizes.character_bytes, "page": sizes.page_bytes,
                      "vendor": sizes.vendor_bytes, "bundle": sizes.bundle_bytes},
            **({"note": note} if note else {}),
        })
    return sizes
