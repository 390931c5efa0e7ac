"""Steering with turning members in the web player against the Python Player, in Chromium: on
the low-res sample with the walk's turning clips (walk_left, walk_right), steering scripts and
call sequences that turn both ways give the same frames (labels, family, latents, roots, yaw,
and world vertices: the turned-back groups decoded as the Python Player decodes them), for the
skinning codec (bones turned per group) and the PCA codec (groups decoded on the CPU)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dynsurf.bundle import Character, load_character
from dynsurf.synth.player import Player
from tests.deploy.conftest import DEPLOY_CODECS, serve_directory, write_module_site
from tests.deploy.test_web_parity import VERTEX_STRIDE, assert_same_frames
from tests.deploy.test_web_steer import _JS_CALLS, _python

pytestmark = pytest.mark.slow

TURNING_CLIPS = "walk,run,walk_left,walk_right,stand"

#: turn left at walking speed, then right faster, leave on the turning member, come back, stop
#: (into the sample's `stand` clip, through the graph)
CALLS: list[tuple[str, Any]] = [
    ("reset", "walk"), ("step", 10), ("steer", (1.3, 100.0)), ("step", 70),
    ("steer", (2.2, -40.0)), ("step", 60), ("steer", (1.2, 200.0)), ("step", 25),
    ("request", "walk_left"), ("step", 30), ("steer", (1.5, 0.0)), ("step", 60),
    ("stop", None), ("step", 40),
]


@pytest.fixture(scope="module")
def turning_sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from dynsurf.data.sample.generate import build_sample

    return build_sample(tmp_path_factory.mktemp("turn-sample") / "sample", clips=TURNING_CLIPS,
                        resolution="low")


@pytest.fixture(scope="module", params=sorted(DEPLOY_CODECS))
def turning_bundle(request: pytest.FixtureRequest, turning_sample: Path,
                   tmp_path_factory: pytest.TempPathFactory) -> Path:
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model
    codec = request.param
    root = tmp_path_factory.mktemp(f"turn-{codec}")
    model = train_model(turning_sample, root / "model", codec_name=codec,
                        config=FitConfig(**DEPLOY_CODECS[codec]))  # type: ignore[arg-type]
    graph = save_graph(build_graph(open_input(model)).graph, root / "graph")
    return build_bundle(model, graph, root / f"{codec}.character")


@pytest.fixture(scope="module")
def character(turning_bundle: Path) -> Character:
    return load_character(turning_bundle)


@pytest.fixture(scope="module")
def js_page(browser: Any, turning_bundle: Path, tmp_path_factory: pytest.TempPathFactory
            ) -> Iterator[Any]:
    site = write_module_site(turning_bundle, tmp_path_factory.mktemp("web-steer-turn"))
    with serve_directory(site) as url:
        page = browser.new_page()
        page.goto(url + "modules.html")
        page.wait_for_function("window.dynsurfModulesReady === true", timeout=30_000)
        page.evaluate("""async () => {
            const M = window.dynsurfModules;
            window.ch = await M.character.loadCharacter("character/");
            window.frameOut = (frames, stride) => JSON.stringify(frames.map((f, i) => ({
                ...f, latent: Array.from(f.latent),
                vertices: i % stride === 0 || i === frames.length - 1
                    ? Array.from(M.script.worldVertices(window.ch, f)) : null})));
        }""")
        yield page
        page.close()


def _turned(frames) -> int:
    return sum(bool(np.any(f.mix_yaws)) for f in frames)


@pytest.mark.parametrize("fps", [30.0, 60.0], ids=["capture-rate", "60fps"])
def test_turning_calls_match_python(js_page: Any, character: Character, fps: float) -> None:
    fam = character.graph.families[0]
    assert {"walk_left", "walk_right"} <= set(fam.members)
    py, notes = _python(character, CALLS, fps)
    assert _turned(py) > 20  # the turning members really were blended (turned back)
    assert {f.motion for f in py} >= {"walk", "walk_left", "stand"}
    res = json.loads(js_page.evaluate(_JS_CALLS, [CALLS, fps, 1]))
    assert [f["family"] for f in res["frames"]] == [f.family for f in py]
    assert_same_frames(py, json.dumps(res["frames"]), float(js_page.evaluate("window.ch.diagonal")))
    assert res["notes"] == notes


def test_turning_script_matches_python(js_page: Any, character: Character) -> None:
    from dynsurf.synth.drivers import script_frames
    from dynsurf.synth.script import parse_script

    text = "walk 1s, steer 1.4 90 3s, steer 2.8 -60 2s, steer 1.2 0 2s, stop 1s"
    actions = parse_script(text, character.motions)
    py = list(script_frames(Player(character, fps=60.0, motion="walk"), actions))
    assert _turned(py) > 20
    js = js_page.evaluate("""([text, stride]) => window.frameOut(
        window.dynsurfModules.script.runScript(window.ch, text, 60), stride)""",
                          [text, VERTEX_STRIDE])
    assert [f["family"] for f in json.loads(js)] == [f.family for f in py]
    assert_same_frames(py, js, float(js_page.evaluate("window.ch.diagonal")))
