"""The JavaScript Player (web/js/player.js, script.js) against the Python Player, in Debian's
Chromium: for scripts with transitions, loops, a jump, a path follow and 60 fps output, the same
motions, nodes and labels, latents within 1e-5, world vertices within 1e-4 of the diagonal, for
the dynsurf and the pca character."""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dynsurf.bundle import Character, load_character
from dynsurf.errors import InputError
from dynsurf.synth.drivers import path_frames, script_frames
from dynsurf.synth.player import Player, PlayerFrame
from dynsurf.synth.script import parse_script
from tests.deploy.conftest import serve_directory, write_module_site

pytestmark = pytest.mark.slow

#: long enough for several transitions and loop wraps (walk is 38 frames, 4 s wraps it thrice)
LONG_SCRIPT = "walk 3s, run 2s, jump, walk 1s, dance_a, run 3s, walk 4s, jump 20f, dance_a 500ms"
SHORT_SCRIPT = "walk 2s, run, jump, dance_a 1.5s, walk"
PATH = [[0.0, 0.0], [3.0, 0.0], [4.0, 2.5], [2.0, 4.0]]
PATH_ACTIONS = [(0.4, "jump"), (0.8, "run")]
#: every k-th frame's world vertices are compared (all frames' labels and latents are)
VERTEX_STRIDE = 5


@pytest.fixture(scope="module")
def js_page(browser: Any, deploy_character: Path, tmp_path_factory: pytest.TempPathFactory
            ) -> Iterator[Any]:
    """A page with the player modules and the character loaded as `window.ch`."""
    site = write_module_site(deploy_character, tmp_path_factory.mktemp("web-parity"))
    with serve_directory(site) as url:
        page = browser.new_page()
        page.goto(url + "modules.html")
        page.wait_for_function("window.dynsurfModulesReady === true", timeout=30_000)
        page.evaluate("""async () => {
            const M = window.dynsurfModules;
            if (!M.player || !M.script) throw new Error("player.js / script.js failed to load");
            window.ch = await M.character.loadCharacter("character/");
            // one JSON string: Playwright checks every element of a returned array (slow)
            window.frameOut = (frames, stride) => JSON.stringify(frames.map((f, i) => ({
                ...f, latent: Array.from(f.latent),
                vertices: i % stride === 0 || i === frames.length - 1
                    ? Array.from(M.script.worldVertices(window.ch, f)) : null})));
        }""")
        yield page
        page.close()


@pytest.fixture(scope="module")
def character(deploy_character: Path) -> Character:
    return load_character(deploy_character)


def _diagonal(page: Any) -> float:
    return float(page.evaluate("window.ch.diagonal"))


def assert_same_frames(py: Sequence[PlayerFrame], js_json: str, diagonal: float) -> None:
    js: list[dict[str, Any]] = json.loads(js_json)
    assert len(js) == len(py), (len(js), len(py))
    compared = 0
    for i, (a, b) in enumerate(zip(py, js, strict=True)):
        where = f"frame {i}"
        assert (b["motion"], b["node"], b["state"]) == (a.motion, a.node, a.state), where
        assert (b["sourceMotion"], b["targetMotion"], b["edgeKind"], b["sourceNode"]) == (
            a.source_motion, a.target_motion, a.edge_kind, a.source_node), where
        assert b["blendWeight"] == pytest.approx(a.blend_weight, abs=1e-9), where
        assert b["time"] == pytest.approx(a.time, abs=1e-12), where
        assert a.latent is not None
        assert np.abs(np.array(b["latent"]) - a.latent).max() <= 1e-5, where
        assert np.abs(np.array(b["position"]) - a.position).max() <= 1e-6 * diagonal, where
        assert abs(b["yaw"] - a.yaw) <= 1e-9, where
        if b["vertices"] is not None:
            v = np.array(b["vertices"]).reshape(-1, 3)
            assert np.abs(v - a.vertices).max() <= 1e-4 * diagonal, where
            compared += 1
    assert compared >= len(py) // VERTEX_STRIDE


def _coverage(frames: Sequence[PlayerFrame]) -> dict[str, int]:
    """What a run exercised: transitions entered, loop wraps, jump frames, interpolated frames."""
    entered = sum(1 for a, b in zip(frames, frames[1:], strict=False)
                  if b.state == "blend" and b.edge_kind == "transition"
                  and (a.state != "blend" or a.edge_kind != "transition"))
    wraps = sum(1 for a, b in zip(frames, frames[1:], strict=False)
                if b.edge_kind == "loop" and a.edge_kind != "loop")
    return {"transitions": entered, "loops": wraps,
            "jump": sum(f.motion == "jump" for f in frames),
            "motions": len({f.motion for f in frames})}


def _python_script(ch: Character, text: str, fps: float | None) -> list[PlayerFrame]:
    actions = parse_script(text, ch.motions)
    return list(script_frames(Player(ch, fps=fps, motion=actions[0].motion), actions))


@pytest.mark.parametrize(("text", "fps"), [(SHORT_SCRIPT, None), (LONG_SCRIPT, 60.0)],
                         ids=["capture-rate", "long-60fps"])
def test_script_matches_python(js_page: Any, character: Character, text: str,
                               fps: float | None) -> None:
    py = _python_script(character, text, fps)
    cov = _coverage(py)
    assert cov["transitions"] >= 4 and cov["jump"] > 0 and cov["motions"] == 4, cov
    if text == LONG_SCRIPT:
        assert cov["loops"] >= 2 and cov["transitions"] >= 6, cov
    js = js_page.evaluate("""([text, fps, stride]) => window.frameOut(
        window.dynsurfModules.script.runScript(window.ch, text, fps), stride)""",
                          [text, fps, VERTEX_STRIDE])
    assert_same_frames(py, js, _diagonal(js_page))


def test_path_follow_matches_python(js_page: Any, character: Character) -> None:
    p = Player(character, fps=60.0, motion="walk")
    py = list(path_frames(p, np.array(PATH), PATH_ACTIONS, motion="walk"))
    assert {"walk", "jump", "run"} <= {f.motion for f in py}
    js = js_page.evaluate("""([pts, acts, stride]) => window.frameOut(
        window.dynsurfModules.script.runPath(window.ch, pts, acts, {motion: "walk", fps: 60}),
        stride)""", [PATH, [list(a) for a in PATH_ACTIONS], VERTEX_STRIDE])
    assert_same_frames(py, js, _diagonal(js_page))
    # it really steered: the run ends far from the straight line it started on
    assert abs(py[-1].position[2]) > 1.0


def test_api_calls_match_python(js_page: Any, character: Character) -> None:
    """reset / request / requestFrame between steps at 60 fps (the look-ahead rewind)."""
    node = character.frame_offsets()["dance_a"] + 20
    calls: list[tuple[str, Any]] = [("step", 7), ("request", "run"), ("step", 1),
                                    ("request", "jump"), ("step", 30), ("frame", node),
                                    ("step", 90), ("reset", "run"), ("step", 5),
                                    ("request", "run"), ("step", 3), ("request", "walk"),
                                    ("step", 40)]
    p = Player(character, fps=60.0)
    py: list[PlayerFrame] = []
    for op, arg in calls:
        if op == "step":
            py.extend(p.step() for _ in range(arg))
        elif op == "request":
            p.request(arg)
        elif op == "frame":
            p.request_frame(arg)
        else:
            p.reset(arg)
    assert node in {f.node for f in py}  # the requested frame was reached
    js = js_page.evaluate("""([calls, stride]) => {
        const p = new window.dynsurfModules.player.Player(window.ch, {fps: 60});
        const out = [];
        for (const [op, arg] of calls) {
            if (op === "step") for (let i = 0; i < arg; i++) out.push(p.step());
            else if (op === "request") p.request(arg);
            else if (op === "frame") p.requestFrame(arg);
            else p.reset(arg);
        }
        return window.frameOut(out, stride);
    }""", [calls, VERTEX_STRIDE])
    assert_same_frames(py, js, _diagonal(js_page))


@pytest.mark.parametrize("deploy_character", ["dynsurf"], indirect=True)
def test_cli_render_export_matches_javascript(js_page: Any, deploy_character: Path,
                                              tmp_path: Path) -> None:
    """`dynsurf render --script ... --fps 60 --export` against the JS frames' world vertices."""
    from typer.testing import CliRunner

    from dynsurf.cli import app
    from dynsurf.data.formats import read_sequence

    out = tmp_path / "run.npz"
    text = "walk 1s, run, jump"
    res = CliRunner().invoke(app, ["render", str(deploy_character), "--script", text,
                                   "--fps", "60", "--export", str(out)])
    assert res.exit_code == 0, res.output
    want, _, _ = read_sequence(out)
    got = np.array(json.loads(js_page.evaluate("""(text) => {
        const S = window.dynsurfModules.script, ch = window.ch;
        const frames = S.runScript(ch, text, 60);
        return JSON.stringify(frames.map(f => Array.from(S.worldVertices(ch, f))));
    }""", text)))
    assert len(want) > 60 and got.shape == (len(want), 3 * want.shape[1])
    assert np.abs(got.reshape(want.shape) - want).max() <= 1e-4 * _diagonal(js_page)


def test_script_errors_match_python(js_page: Any, character: Character) -> None:
    for text in ("walk 2s, fly", "walk 2x", "walk 0s", "jump 2.5f", "  "):
        with pytest.raises(InputError) as err:
            parse_script(text, character.motions)
        msg = js_page.evaluate("""(text) => {
            try { window.dynsurfModules.script.runScript(window.ch, text, 30); return null; }
            catch (e) { return `${e.name}: ${e.message}`; }
        }""", text)
        assert msg == f"ScriptError: {err.value}", text


def test_python_frames_carry_their_latent(character: Character) -> None:
    """PlayerFrame.latent is the linear mix of the captured latents the frame blends
    (what the web parity compares) and `vertices` are the codec's blend of them."""
    p = Player(character, fps=60.0)
    p.request("run")
    z = character.all_latents()
    for f in (p.step() for _ in range(40)):
        assert f.latent is not None and f.latent.dtype == np.float32
        assert 1 <= len(f.mix_nodes) <= 4 and np.isclose(f.mix_weights.sum(), 1.0)
        assert np.allclose(f.latent, f.mix_weights @ z[f.mix_nodes], atol=1e-5)
        rot = np.asarray(f.vertices) - f.position.astype(np.float32)
        centred = character.codec.decode_mix(z[f.mix_nodes], f.mix_weights)
        assert np.allclose(np.linalg.norm(rot, axis=1), np.linalg.norm(centred, axis=1),
                           atol=1e-4)
    g = character.graph
    step = g.edge(int(np.nonzero(g.edges.kind == 0)[0][0]))
    jumps = [g.edge(int(e)) for e in np.nonzero(g.edges.kind != 0)[0]]
    assert p.heading_offset(step) == 0.0
    assert all(-np.pi <= p.heading_offset(e) <= np.pi for e in jumps)
    flat = Player(character, heading_correction=False)
    assert all(flat.heading_offset(e) == 0.0 for e in jumps)


def test_real_page_script_matches_python(browser: Any, deploy_character: Path,
                                         character: Character,
                                         tmp_path_factory: pytest.TempPathFactory) -> None:
    """The same parity through the page `dynsurf web` writes: `window.dynsurf.script` and
    `window.dynsurf.vertices` (docs/web.md's test API)."""
    from dynsurf.deploy.site import write_site

    out = tmp_path_factory.mktemp("web-parity-site") / "site"
    write_site(deploy_character, out)
    py = _python_script(character, LONG_SCRIPT, 60.0)
    with serve_directory(out) as url:
        page = browser.new_page()
        page.set_viewport_size({"width": 320, "height": 240})  # software GL: few pixels
        try:
            page.goto(url + "?shadows=0")
            page.evaluate("window.dynsurf.ready")
            got = json.loads(page.evaluate(
                "([t, fps]) => JSON.stringify(window.dynsurf.script(t, fps))", [LONG_SCRIPT, 60]))
            picks = list(range(0, len(py), 97)) + [len(py) - 1]
            verts = json.loads(page.evaluate(
                "(picks) => JSON.stringify(picks.map(i => window.dynsurf.vertices(i)))", picks))
        finally:
            page.close()
    diagonal = float(json.loads((out / "character" / "character.json").read_text())["diagonal"])
    assert len(got) == len(py)
    for i, (a, b) in enumerate(zip(py, got, strict=True)):
        assert (b["motion"], b["node"]) == (a.motion, a.node), i
        assert a.latent is not None and np.abs(np.array(b["latent"]) - a.latent).max() <= 1e-5
        assert np.abs(np.array(b["position"]) - a.position).max() <= 1e-6 * diagonal, i
        assert abs(b["yaw"] - a.yaw) <= 1e-9, i
    for i, v in zip(picks, verts, strict=True):
        err = np.abs(np.array(v).reshape(-1, 3) - py[i].vertices).max()
        assert err <= 1e-4 * diagonal, (i, err)


def test_player_errors_match_python(js_page: Any, character: Character) -> None:
    """Bad requests are refused with the Python Player's messages."""
    cases: list[tuple[str, Any]] = [("request", "fly"), ("frame", 10**6), ("frame", -1),
                                    ("follow", "fly")]
    for op, arg in cases:
        q = Player(character)
        with pytest.raises(InputError) as err:
            if op == "request":
                q.request(arg)
            elif op == "frame":
                q.request_frame(arg)
            else:
                q.follow(np.array(PATH), motion=arg)
        msg = js_page.evaluate("""([op, arg, path]) => {
            const p = new window.dynsurfModules.player.Player(window.ch);
            try {
                if (op === "request") p.request(arg);
                else if (op === "frame") p.requestFrame(arg);
                else p.follow(path, [], {motion: arg});
                return null;
            } catch (e) { return `${e.name}: ${e.message}`; }
        }""", [op, arg, PATH])
        assert msg == f"PlayerError: {err.value}", (op, arg)


def test_python_player_figures_the_page_ships(character: Character) -> None:
    """Player.size / Player.travel (shipped in character.json) mean what they say."""
    from dynsurf.synth.root_motion import to_ground

    p = Player(character)
    for m in character.motions:
        heading, length = p.travel(m)
        g = to_ground(character.roots[m].astype(np.float64), character.up_axis)
        assert length == pytest.approx(np.linalg.norm(np.diff(g, axis=0), axis=1).sum())
        d = g[-1] - g[0]
        assert heading == pytest.approx(np.arctan2(d[1], d[0]))
        assert p.speed(m) == pytest.approx(length / (character.frames(m) - 1) * character.fps)
    height = character.all_roots()[:, 1]  # the sample is y up
    assert character.up_axis == "y"
    assert p.size > np.ptp(height)
    with pytest.raises(InputError, match="unknown motion"):
        p.travel("fly")


def test_player_fps_is_refused_as_python_refuses_it(js_page: Any, character: Character) -> None:
    """fps 0 and NaN were taken as the capture rate, and Infinity or a string ran a script of
    unbounded length (the tab crashed): the JavaScript Player takes Python's output range,
    `values.OUTPUT_FPS` (1 to 240), shipped in the assets."""
    run = """([fps]) => {
        try { return window.dynsurfModules.script.runScript(window.ch, "walk 1s", fps).length; }
        catch (e) { return `${e.name}: ${e.message}`; } }"""
    for fps in (0, -5, 241):
        with pytest.raises(InputError) as err:
            Player(character, fps=fps)
        assert js_page.evaluate(run, [fps]) == f"PlayerError: {err.value}", fps
    for expr in ("NaN", "Infinity", "'junk'", "'60'"):
        got = js_page.evaluate(f"() => ({run})([{expr}])")
        assert str(got).startswith("PlayerError: player fps must be between 1 and 240"), (expr,
                                                                                      got)
    # the capture rate when not given, any rate from 1 to 240 otherwise
    assert js_page.evaluate(run, [None]) == len(_python_script(character, "walk 1s", None))
    assert js_page.evaluate(run, [29.97]) == len(_python_script(character, "walk 1s", 29.97))
    assert js_page.evaluate(run, [240]) == len(_python_script(character, "walk 1s", 240.0))
