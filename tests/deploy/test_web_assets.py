"""The web player's character assets (dynsurf.deploy.web_assets + web/js/character.js): exact
arrays, compact, decoded in Chromium like the Python codec, tampering refused."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dynsurf.bundle import load_character
from dynsurf.codec.structure import LinearStructure, SkinStructure, decoder_structure
from dynsurf.deploy.web_assets import write_web_character
from tests.deploy.conftest import serve_directory, write_module_site

pytestmark = pytest.mark.slow


def _arrays(directory: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """character.json and every array of character.bin, read independently with numpy."""
    manifest = json.loads((directory / "character.json").read_text())
    payload = (directory / manifest["payload"]["file"]).read_bytes()
    out = {}
    for name, info in manifest["arrays"].items():
        dt = np.dtype(info["dtype"]).newbyteorder("<")
        a = np.frombuffer(payload, dt, count=int(np.prod(info["shape"])), offset=info["offset"])
        out[name] = a.reshape(info["shape"])
    return manifest, out


@pytest.fixture(scope="module")
def written(deploy_character: Path, tmp_path_factory: pytest.TempPathFactory
            ) -> tuple[Path, Path]:
    out = tmp_path_factory.mktemp("web-assets") / "character"
    write_web_character(load_character(deploy_character), out)
    return deploy_character, out


def test_arrays_are_the_bundle_exactly(written: tuple[Path, Path]) -> None:
    bundle, out = written
    ch = load_character(bundle)
    manifest, a = _arrays(out)
    assert manifest["motions"][0]["color"] == "#3373d9"  # PALETTE[0] of `dynsurf play`
    assert [m["name"] for m in manifest["motions"]] == ch.motions
    assert np.array_equal(a["latents"], ch.all_latents())  # bit for bit
    assert np.array_equal(a["roots"], ch.all_roots())
    assert np.array_equal(a["faces"].astype(np.int64), ch.faces)
    s = decoder_structure(ch.codec)
    if isinstance(s, LinearStructure):
        assert np.array_equal(a["mean"], s.mean)
        assert np.array_equal(a["basis"].astype(np.float32), s.basis)
    else:
        assert np.array_equal(a["rest"], s.rest)
        assert np.array_equal(a["index"], s.index)
        assert np.array_equal((a["weight"] / 255.0).astype(np.float32), s.weight)
        assert np.array_equal(a["x0"], s.x0)
        assert a["basis"].dtype == np.float16
        assert np.array_equal(a["basis"].astype(np.float32), s.basis)
    g = ch.graph
    for name, want in (("edge_src", g.edges.src), ("edge_dst", g.edges.dst),
                       ("warp_u", g.edges.warp_u), ("warp_v", g.edges.warp_v)):
        assert np.array_equal(a[name], want), name
    none = manifest["graph"]["no_edge"]
    table = np.where(a["next_edge"] == none, -1, a["next_edge"].astype(np.int64))
    assert np.array_equal(table, g.next_edge_table)
    assert np.array_equal(a["default_next"], g.default_next)


def test_assets_are_compact(written: tuple[Path, Path]) -> None:
    bundle, out = written
    total = sum(p.stat().st_size for p in out.iterdir())
    bundle_bytes = sum(p.stat().st_size for p in bundle.rglob("*") if p.is_file())
    assert total <= 1.5 * bundle_bytes, (total, bundle_bytes)


@pytest.fixture(scope="module")
def module_page(browser: Any, deploy_character: Path, tmp_path_factory: pytest.TempPathFactory
                ) -> Iterator[tuple[Any, Path]]:
    site = write_module_site(deploy_character, tmp_path_factory.mktemp("web-site"))
    with serve_directory(site) as url:
        page = browser.new_page()
        page.goto(url + "modules.html")
        page.wait_for_function("window.dynsurfModulesReady === true", timeout=30_000)
        yield page, site
        page.close()


def test_javascript_decode_matches_python(module_page: tuple[Any, Path],
                                          deploy_character: Path) -> None:
    page, _ = module_page
    ch = load_character(deploy_character)
    z = ch.all_latents()
    picks = [0, len(z) // 3, len(z) - 1]
    got = page.evaluate(
        """async (picks) => {
            const c = window.dynsurfModules.character;
            const ch = await c.loadCharacter("character/");
            const d = ch.latentDim, out = [];
            for (const i of picks) {
                const z = ch.latents.subarray(i * d, (i + 1) * d);
                const skin = ch.decoder.kind === "skin";
                out.push({v: Array.from(c.decodeCentred(ch, z)),
                          bones: skin ? Array.from(ch.decoder.bones(z)) : null});
            }
            return {out, diagonal: ch.diagonal, n: ch.numVertices, motions: ch.motions};
        }""", picks)
    assert got["motions"] == ch.motions and got["n"] == ch.num_vertices
    s = decoder_structure(ch.codec)
    for i, res in zip(picks, got["out"], strict=True):
        want = ch.codec.decode(z[i])
        err = np.abs(np.array(res["v"]).reshape(-1, 3) - want).max()
        assert err <= 1e-5 * got["diagonal"], (i, err)
        if res["bones"] is not None:
            assert isinstance(s, SkinStructure)
            assert np.allclose(np.array(res["bones"]).reshape(-1, 3, 4), s.bones(z[i]),
                               atol=1e-6, rtol=1e-6)


def test_javascript_refuses_tampered_payload(module_page: tuple[Any, Path]) -> None:
    page, site = module_page
    bad = site / "bad"
    bad.mkdir(exist_ok=True)
    payload = (site / "character" / "character.bin").read_bytes()
    (bad / "character.bin").write_bytes(payload[:-8])
    manifest = json.loads((site / "character" / "character.json").read_text())
    (bad / "character.json").write_text(json.dumps(manifest))
    msg = page.evaluate("""async () => {
        try { await window.dynsurfModules.character.loadCharacter("bad/"); return null; }
        catch (e) { return `${e.name}: ${e.message}`; }
    }""")
    assert msg is not None and msg.startswith("CharacterError") and "truncated" in msg
    assert "bad/character.bin" in msg
    escape = site / "escape"
    escape.mkdir(exist_ok=True)
    manifest["payload"]["file"] = "../character/character.bin"
    (escape / "character.json").write_text(json.dumps(manifest))
    msg = page.evaluate("""async () => {
        try { await window.dynsurfModules.character.loadCharacter("escape/"); return null; }
        catch (e) { return `${e.name}: ${e.message}`; }
    }""")
    assert msg is not None and "plain file name" in msg


def test_narrow_dtypes_are_checked_not_assumed() -> None:
    from dynsurf.deploy.web_assets import _Packer, _uint_dtype
    from dynsurf.errors import FormatError

    assert _uint_dtype(255) == np.uint8 and _uint_dtype(256) == np.uint16
    assert _uint_dtype(70_000) == np.uint32
    pack = _Packer([], {})
    pack.add("ok", np.arange(3), np.uint8)
    pack.add("after", np.ones(1), np.float64)
    assert int(pack.table["after"]["offset"]) % 8 == 0  # aligned for a Float64Array view
    with pytest.raises(FormatError, match="does not fit uint8"):
        pack.add("big", np.array([300]), np.uint8)
    with pytest.raises(FormatError, match="does not fit uint16"):
        pack.add("negative", np.array([-1]), np.uint16)


def test_javascript_refuses_hostile_names(module_page: tuple[Any, Path]) -> None:
    page, site = module_page
    manifest = json.loads((site / "character" / "character.json").read_text())
    bad = site / "dup"
    bad.mkdir(exist_ok=True)
    (bad / "character.bin").write_bytes((site / "character" / "character.bin").read_bytes())
    manifest["motions"][1]["name"] = manifest["motions"][0]["name"]
    (bad / "character.json").write_text(json.dumps(manifest))
    msg = page.evaluate("""async () => {
        try { await window.dynsurfModules.character.loadCharacter("dup/"); return null; }
        catch (e) { return `${e.name}: ${e.message}`; }
    }""")
    assert msg is not None and "distinct" in msg


@pytest.mark.parametrize("deploy_character", ["dynsurf"], indirect=True)
def test_bones_of_player_frames_are_the_codecs_blend(module_page: tuple[Any, Path],
                                                     deploy_character: Path) -> None:
    """bones(frame.latent): a frame of one captured frame gets that frame's bones (the full
    product on a copy of the latent); a frame mixing several gets the rotation-aware mix of
    their bones, the same as the Python codec's (`bone_blend.mix_bones`), for play, blend and
    upsampled frames."""
    from dynsurf.codec.bone_blend import mix_bones

    page, _ = module_page
    ch = load_character(deploy_character)
    if ch.codec.name != "dynsurf":
        pytest.skip("only the skin decoder has bones")
    got = page.evaluate("""async () => {
        const M = window.dynsurfModules;
        const { LATENT_MIX } = await import("./js/blend.js");
        const ch = await M.character.loadCharacter("character/");
        const frames = M.script.runScript(ch, "walk 1s, run, jump, dance_a 1s", 60);
        const states = new Set(), out = [];
        for (const [i, f] of frames.entries()) {
            const mix = LATENT_MIX.get(f.latent);
            const bones = Array.from(ch.decoder.bones(f.latent));
            const full = Array.from(ch.decoder.bones(Float32Array.from(f.latent)));
            out.push({mix, bones, full});
            states.add(`${f.state}:${i % 2 === 0 ? "key" : "between"}`);  // 30 fps keys
        }
        return JSON.stringify({states: [...states].sort(), out});
    }""")
    res = json.loads(got)
    assert res["states"] == ["blend:between", "blend:key", "play:between", "play:key"], res
    z = ch.all_latents()
    K = ch.codec.num_bones
    several = 0
    for f in res["out"]:
        nodes, weights = np.array(f["mix"][0::2], np.int64), np.array(f["mix"][1::2])
        js = np.array(f["bones"]).reshape(K, 3, 4)
        scale = float(np.abs(js).max())
        if len(nodes) == 1:
            assert np.abs(js - np.array(f["full"]).reshape(K, 3, 4)).max() <= 1e-6 * scale
            continue
        several += 1
        A = ch.codec.bones(z[nodes]).astype(np.float64)[None]
        want = mix_bones(A, weights[None], ch.codec.pivots)[0]
        assert np.abs(js - want).max() <= 1e-5 * scale, (nodes, weights)
    assert several > 0


def test_javascript_refuses_bad_sizes(module_page: tuple[Any, Path]) -> None:
    page, site = module_page
    manifest = json.loads((site / "character" / "character.json").read_text())
    payload = (site / "character" / "character.bin").read_bytes()
    for i, (key, value) in enumerate((("latent_dim", 0), ("up_axis", "w"), ("num_faces", 1))):
        bad = site / f"sizes{i}"
        bad.mkdir(exist_ok=True)
        (bad / "character.bin").write_bytes(payload)
        (bad / "character.json").write_text(json.dumps({**manifest, key: value}))
        msg = page.evaluate("""async (dir) => {
            try { await window.dynsurfModules.character.loadCharacter(dir); return null; }
            catch (e) { return `${e.name}: ${e.message}`; }
        }""", f"sizes{i}/")
        assert msg is not None and msg.startswith(f"CharacterError: sizes{i}/character"), msg


def test_ui_rules_are_written_from_python(written: tuple[Path, Path]) -> None:
    """The page copied the viewer's UI rules and drifted (its follow lag 0.5 s, the viewer's
    0.15 s; its ?fps bound 240, the Player's 1000): the assets now carry them."""
    from dynsurf.deploy.web_assets import WEB_VERSION
    from dynsurf.synth import ui_rules
    from dynsurf.synth.player import MAX_FPS

    manifest, _ = _arrays(written[1])
    assert manifest["version"] == WEB_VERSION == 3
    assert manifest["ui"] == ui_rules.ui_rules_json()
    assert manifest["ui"]["camera"]["lag_s"] == ui_rules.CAMERA_LAG_S
    assert manifest["ui"]["fps"]["max"] == MAX_FPS


#: the page's own modules (not vendor/)
_WEB_JS = sorted((Path(__file__).resolve().parents[2] / "src/dynsurf/deploy/web/js").glob("*.js"))


def test_no_javascript_constant_copies_a_ui_rule() -> None:
    """app.js had `CAMERA_LAG_S = 0.5 // as the Python viewer's`, CIRCLE_RADIUS, the lap's 0.9
    and the ?fps bound; player.js MAX_FPS: every one of them is read from the assets now."""
    import re

    from dynsurf.synth import ui_rules

    names = sorted({n for n in vars(ui_rules) if n.isupper()} | {"MAX_FPS"})
    assert "CAMERA_LAG_S" in names and "LAP_FRACTION" in names
    assert _WEB_JS, "no web modules found"
    declared = re.compile(r"\b(?:const|let|var)\s+(" + "|".join(names) + r")\b")
    copies = [f"{p.name}: {m.group(0)}" for p in _WEB_JS for m in declared.finditer(p.read_text())]
    assert copies == []
    lap = re.compile(r"0\.9\s*\*\s*2|\"fps\",\s*\d+,\s*\d+,\s*\d+")  # the old lap, ?fps bound
    assert [p.name for p in _WEB_JS if lap.search(p.read_text())] == []


def test_javascript_reads_the_ui_rules_and_refuses_a_file_without_them(
        module_page: tuple[Any, Path]) -> None:
    page, site = module_page
    manifest = json.loads((site / "character" / "character.json").read_text())
    payload = (site / "character" / "character.bin").read_bytes()
    ui = manifest["ui"]

    def load(name: str, doc: dict[str, Any], then: str = "ch.ui") -> Any:
        d = site / name
        d.mkdir(exist_ok=True)
        (d / "character.bin").write_bytes(payload)
        (d / "character.json").write_text(json.dumps(doc))
        return page.evaluate("""async ([dir, then]) => {
            const M = window.dynsurfModules;
            try { const ch = await M.character.loadCharacter(dir); return eval(then); }
            catch (e) { return `${e.name}: ${e.message}`; }
        }""", [f"{name}/", then])

    got = load("ui-ok", manifest)
    assert got["camera"] == {"lagS": ui["camera"]["lag_s"],
                             "velocitySmoothingS": ui["camera"]["velocity_smoothing_s"],
                             "jumpSpeed": ui["camera"]["jump_speed"]}
    assert got["circle"]["lapFraction"] == ui["circle"]["lap_fraction"]
    assert got["circle"]["action"] == ui["circle"]["action"]
    assert got["pathMotion"] == ui["path_motion"] and got["fps"] == ui["fps"]
    # the JavaScript Player's fps range is the assets' (values.OUTPUT_FPS, the CLI's --fps)
    narrow = {**manifest, "ui": {**ui, "fps": {**ui["fps"], "max": 500}}}
    msg = load("ui-fps", narrow, 'M.script.runScript(ch, "walk 1s", 600).length')
    assert str(msg).startswith("PlayerError: player fps must be between 1 and 500, got 600"), msg
    # a character without the rules, or an older file, is refused with one clear message
    msg = load("ui-none", {k: v for k, v in manifest.items() if k != "ui"})
    assert msg.startswith('CharacterError: ui-none/character.json: no "ui" rules'), msg
    assert "rewrite the site with dynsurf web" in msg
    msg = load("ui-bad", {**manifest, "ui": {**ui, "camera": {"lag_s": -1}}})
    assert msg.startswith('CharacterError: ui-bad/character.json: malformed "ui" rules'), msg
    msg = load("ui-v2", {**manifest, "version": 2})
    assert "not a dynsurf.web-character v3 file" in msg and "version 2" in msg, msg
