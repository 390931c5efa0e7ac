"""Regressions from probing `dynsurf export CHARACTER` and `dynsurf web` with hostile inputs
(file names that need URI escaping, ...)."""

from __future__ import annotations

import json
from pathlib import Path
from urllib.parse import unquote

import pytest

from dynsurf.bundle import load_character
from dynsurf.deploy.glb import export_gltf
from tests.deploy.test_glb import _validate, assert_every_keyframe_exact


def test_gltf_buffer_uri_is_escaped_for_a_name_with_spaces_hash_and_percent(
        pca_character: Path, tmp_path: Path) -> None:
    char = load_character(pca_character)
    out = tmp_path / "my char#1 100%.gltf"
    res = export_gltf(char, out)
    bin_path = tmp_path / "my char#1 100%.bin"
    assert res.paths == [out, bin_path] and bin_path.is_file()
    uri = json.loads(out.read_text())["buffers"][0]["uri"]
    # a relative URI reference (RFC 3986): '#' would start a fragment, '%' an escape
    assert " " not in uri and "#" not in uri and unquote(uri) == bin_path.name
    report = _validate(out)
    bad = [m for m in report["issues"]["messages"] if m["severity"] <= 1]
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, bad
    assert_every_keyframe_exact(char, out)


@pytest.mark.parametrize("name", ["plain.gltf"])
def test_plain_gltf_buffer_uri_is_the_bare_name(pca_character: Path, tmp_path: Path,
                                                name: str) -> None:
    export_gltf(load_character(pca_character), tmp_path / name)
    assert json.loads((tmp_path / name).read_text())["buffers"][0]["uri"] == "plain.bin"
