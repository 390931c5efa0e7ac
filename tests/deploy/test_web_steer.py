"""Steering in the web player (web/js/steer.js, families.js, player.js) against the Python
Player (synth/steer.py), in Debian's Chromium: the character assets carry the graph's motion
families; steer / stop / request sequences give the same frames (labels, family, latents within
1e-5, roots, yaw, vertices), as the other parity tests; a character without families refuses."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dynsurf.bundle import Character, load_character
from dynsurf.synth.player import Player, PlayerFrame
from tests.deploy.conftest import serve_directory, write_module_site
from tests.deploy.test_web_parity import VERTEX_STRIDE, assert_same_frames

pytestmark = pytest.mark.slow

#: steer into the family from the dance, change speed and heading inside it, ask for a speed
#: outside its range, leave for the jump through the graph, come back, stop
CALLS: list[tuple[str, Any]] = [
    ("reset", "dance_a"), ("step", 6), ("steer", (1.5, 90.0)), ("step", 150),
    ("steer", (2.4, 0.0)), ("step", 1), ("steer", (2.0, -30.0)), ("step", 80),
    ("steer", (9.0, 0.0)), ("step", 40), ("request", "jump"), ("step", 70),
    ("steer", (1.2, 180.0)), ("step", 110), ("stop", None), ("step", 60),
]


#: steering again (or stopping) while the weights are still leaving for a request drops it:
#: a later path in the member then leaves the family for the path, not for the old request
_LEAVE = [("reset", "walk"), ("step", 20), ("steer", (2.0, 0.0)), ("step", 60)]
_PATH = ("follow", [[0.0, 0.0], [6.0, 6.0], [12.0, 0.0]])
CALLS_LEAVING: dict[str, list[tuple[str, Any]]] = {
    "steer-again": [*_LEAVE, ("request", "jump"), ("step", 4), ("steer", (1.5, 45.0)),
                    ("step", 70), _PATH, ("step", 60)],
    "stop": [*_LEAVE, ("request", "dance_a"), ("step", 3), ("stop", None), ("step", 40),
             _PATH, ("step", 60)],
}


@pytest.fixture(scope="module")
def character(dynsurf_character: Path) -> Character:
    return load_character(dynsurf_character)


@pytest.fixture(scope="module")
def js_page(browser: Any, dynsurf_character: Path, tmp_path_factory: pytest.TempPathFactory
            ) -> Iterator[Any]:
    site = write_module_site(dynsurf_character, tmp_path_factory.mktemp("web-steer"))
    with serve_directory(site) as url:
        page = browser.new_page()
        page.goto(url + "modules.html")
        page.wait_for_function("window.dynsurfModulesReady === true", timeout=30_000)
        page.evaluate("""async () => {
            const M = window.dynsurfModules;
            if (!M.player || !M.script) throw new Error("player.js / script.js failed to load");
            window.ch = await M.character.loadCharacter("character/");
            window.frameOut = (frames, stride) => JSON.stringify(frames.map((f, i) => ({
                ...f, latent: Array.from(f.latent),
                vertices: i % stride === 0 || i === frames.length - 1
                    ? Array.from(M.script.worldVertices(window.ch, f)) : null})));
        }""")
        yield page
        page.close()


def _python(character: Character, calls: list[tuple[str, Any]], fps: float
            ) -> tuple[list[PlayerFrame], list[str]]:
    p = Player(character, fps=fps)
    out: list[PlayerFrame] = []
    for op, arg in calls:
        if op == "step":
            out.extend(p.step() for _ in range(arg))
        elif op == "steer":
            p.steer(*arg)
        elif op == "stop":
            p.stop()
        elif op == "request":
            p.request(arg)
        elif op == "follow":
            p.follow(np.array(arg), motion="walk")
        else:
            p.reset(arg)
    return out, p.steer_notes


_JS_CALLS = """([calls, fps, stride]) => {
    const p = new window.dynsurfModules.player.Player(window.ch, {fps});
    const out = [];
    for (const [op, arg] of calls) {
        if (op === "step") for (let i = 0; i < arg; i++) out.push(p.step());
        else if (op === "steer") p.steer(arg[0], arg[1]);
        else if (op === "stop") p.stop();
        else if (op === "request") p.request(arg);
        else if (op === "follow") p.follow(arg, [], {motion: "walk"});
        else p.reset(arg);
    }
    return JSON.stringify({frames: JSON.parse(window.frameOut(out, stride)),
                           notes: p.steerNotes, heading: p.heading});
}"""


def test_assets_carry_the_families(character: Character, js_page: Any) -> None:
    fams = character.graph.families
    assert fams, "the sample's graph has no family (walk + run expected)"
    got = js_page.evaluate("""() => ({
        fams: window.ch.families.map(f => ({name: f.name, members: f.members,
            reference: f.reference, cycles: f.cycles, speeds: f.speeds, turns: f.turns,
            phases: f.phases.map(p => Array.from(p))})),
        rest: window.ch.restMotion})""")
    assert [f["name"] for f in got["fams"]] == [f.name for f in fams]
    for a, b in zip(fams, got["fams"], strict=True):
        assert b["members"] == list(a.members) and b["reference"] == a.reference
        assert b["cycles"] == [list(c) for c in a.cycles]
        assert b["speeds"] == list(a.speeds) and b["turns"] == list(a.turns)
        for p, q in zip(a.phases, b["phases"], strict=True):
            assert np.array_equal(np.asarray(q), p)  # float64, bit for bit
    assert got["rest"] == Player(character).rest_motion()


@pytest.mark.parametrize("fps", [30.0, 60.0], ids=["capture-rate", "60fps"])
def test_steer_calls_match_python(js_page: Any, character: Character, fps: float) -> None:
    py, notes = _python(character, CALLS, fps)
    fam = {f.family for f in py}
    assert len(fam - {""}) == 1 and "" in fam  # it steered in the family and left it
    assert {f.motion for f in py} >= {"walk", "run", "jump", "dance_a"}
    res = json.loads(js_page.evaluate(_JS_CALLS, [CALLS, fps, VERTEX_STRIDE]))
    assert [f["family"] for f in res["frames"]] == [f.family for f in py]
    assert_same_frames(py, json.dumps(res["frames"]), float(js_page.evaluate("window.ch.diagonal")))
    assert res["notes"] == notes and any("above" in n for n in notes)


@pytest.mark.parametrize("case", sorted(CALLS_LEAVING))
def test_steering_while_leaving_matches_python(js_page: Any, character: Character,
                                               case: str) -> None:
    calls = CALLS_LEAVING[case]
    py, _ = _python(character, calls, 60.0)
    assert {f.motion for f in py} <= {"walk", "run"}  # neither the jump nor the dance came
    assert py[-1].family == ""  # the path took it out of the family
    res = json.loads(js_page.evaluate(_JS_CALLS, [calls, 60.0, VERTEX_STRIDE]))
    assert [f["family"] for f in res["frames"]] == [f.family for f in py]
    assert_same_frames(py, json.dumps(res["frames"]), float(js_page.evaluate("window.ch.diagonal")))


def test_heading_matches_python(js_page: Any, character: Character) -> None:
    """Player.heading after steering (what scripts measure relative headings from)."""
    calls: list[tuple[str, Any]] = [("reset", "walk"), ("step", 3), ("steer", (1.4, 120.0)),
                                    ("step", 45)]
    p = Player(character, fps=30.0)
    for op, arg in calls:
        if op == "step":
            for _ in range(arg):
                p.step()
        elif op == "steer":
            p.steer(*arg)
        else:
            p.reset(arg)
    res = json.loads(js_page.evaluate(_JS_CALLS, [calls, 30.0, VERTEX_STRIDE]))
    assert res["heading"] == pytest.approx(p.heading, abs=1e-9)
    assert 0 < p.heading < 120.0  # on its way, turning counter-clockwise


def test_steer_errors(js_page: Any) -> None:
    msg = js_page.evaluate("""() => {
        const p = new window.dynsurfModules.player.Player(window.ch);
        try { p.steer(-1, 0); return null; } catch (e) { return `${e.name}: ${e.message}`; }
    }""")
    assert msg is not None and msg.startswith("PlayerError: steer needs a finite speed >= 0")


@pytest.mark.parametrize("text", [
    "walk 1s, steer 1.5 90 3s, steer 2.6 -45 2s, jump, steer 9 0 1s, stop 2s",
    "steer 2 30 2s, dance_a 1s, steer 1.2 -120 3s",
], ids=["from-walk", "steer-first"])
def test_steer_scripts_match_python(js_page: Any, character: Character, text: str) -> None:
    from dynsurf.synth.drivers import script_frames
    from dynsurf.synth.script import parse_script

    actions = parse_script(text, character.motions)
    p = Player(character, fps=60.0, motion=actions[0].motion)
    py = list(script_frames(p, actions))
    assert {f.family for f in py} >= {"", "locomotion"}
    js = js_page.evaluate("""([text, stride]) => window.frameOut(
        window.dynsurfModules.script.runScript(window.ch, text, 60), stride)""",
                          [text, VERTEX_STRIDE])
    assert [f["family"] for f in json.loads(js)] == [f.family for f in py]
    assert_same_frames(py, js, float(js_page.evaluate("window.ch.diagonal")))


def test_steer_script_errors_match_python(js_page: Any, character: Character) -> None:
    from dynsurf.errors import InputError
    from dynsurf.synth.script import parse_script

    for text in ("walk, steer 1.5 90", "stop", "steer -1 0 2s", "steer 1 x 2s", "stop 0s",
                 "steer 1 0 2.5f"):
        with pytest.raises(InputError) as err:
            parse_script(text, character.motions)
        msg = js_page.evaluate("""(text) => {
            try { window.dynsurfModules.script.parseScript(text, window.ch.motions); return null; }
            catch (e) { return `${e.name}: ${e.message}`; }
        }""", text)
        assert msg == f"ScriptError: {err.value}", text


def test_malformed_families_are_refused(js_page: Any) -> None:
    """A tampered character.json's families give one CharacterError naming the file."""
    msgs = js_page.evaluate("""async () => {
        const M = window.dynsurfModules.character;
        const doc = await (await fetch("character/character.json")).json();
        const bin = await (await fetch("character/character.bin")).arrayBuffer();
        const cases = {
            one_member: (f) => { f.members = f.members.slice(0, 1); },
            unknown_motion: (f) => { f.members[0].motion = "fly"; },
            cycle_outside: (f) => { f.members[0].cycle = [0, 10000]; },
            unsorted: (f) => { f.members.reverse(); },
            phase_count: (f) => { f.members[0].cycle = [f.members[0].cycle[0],
                                                         f.members[0].cycle[1] - 1]; },
            bad_reference: (f) => { f.reference = "dance_a"; },
        };
        const out = {};
        for (const [name, change] of Object.entries(cases)) {
            const m = JSON.parse(JSON.stringify(doc));
            change(m.families[0]);
            try { M.buildCharacter(m, bin); out[name] = null; }
            catch (e) { out[name] = `${e.name}: ${e.message}`; }
        }
        const r = JSON.parse(JSON.stringify(doc));
        r.rest_motion = "__proto__";
        try { M.buildCharacter(r, bin); out.rest = null; }
        catch (e) { out.rest = `${e.name}: ${e.message}`; }
        return out;
    }""")
    for name, msg in msgs.items():
        assert msg is not None, name
        assert msg.startswith("CharacterError: character.json: malformed families"), (name, msg)
