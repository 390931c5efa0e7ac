"""The Player blends through the codec's operator (`Codec.decode_mix`): with the default
skinning codec its blend and in-between frames are bone-space mixes of the captured frames
they name (`PlayerFrame.mix_nodes` / `mix_weights`), not decodes of the lerped latent; and
`render --interpolate` strips are made the same way."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dynsurf.bundle import Character, load_character
from dynsurf.codec.base import Codec
from dynsurf.synth.blend import blend_frames, plan_edge
from dynsurf.synth.player import Player
from dynsurf.synth.root_motion import yaw_matrix

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def character(low_res_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> Character:
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model

    root = tmp_path_factory.mktemp("bone-blend")
    model = train_model(low_res_sample, root / "model", codec_name="dynsurf",
                        config=FitConfig(latent_dim=24, epochs=3, seed=0,
                                         options={"bones": 16, "fit_frames": 96, "target": 0}))
    graph = save_graph(build_graph(open_input(model)).graph, root / "graph")
    return load_character(build_bundle(model, graph, root / "dynsurf.character"))


def _centred(ch: Character, frame) -> np.ndarray:
    return (frame.vertices - frame.position.astype(np.float32)) @ yaw_matrix(
        frame.yaw, ch.up_axis).astype(np.float32)


def test_blend_frames_come_from_the_bone_blend(character):
    z = character.all_latents()
    codec = character.codec
    p = Player(character, motion="walk", heading_correction=False)
    before = p.step()
    p.request("jump")
    route = character.graph.transition(before.node, "jump")
    edge = route[-1]
    frames = [p.step() for _ in range(len(route) + edge.c_l + 2)]
    plan = plan_edge(edge)
    expected = blend_frames(codec, z, plan)
    blends = [f for f in frames if f.state == "blend" and f.source_motion == "walk"
              and f.target_motion == "jump"]
    assert len(blends) == edge.c_l - 1
    diag = float(np.linalg.norm(np.ptp(expected.reshape(-1, 3), axis=0)))
    lerp_gap = 0.0
    for t, f in enumerate(blends, start=1):
        assert list(f.mix_nodes) == [plan.source[t], plan.target[t]]
        assert np.allclose(f.mix_weights, [1 - plan.weight[t], plan.weight[t]])
        got = _centred(character, f)
        assert np.abs(got - expected[t]).max() <= 1e-5 * diag
        lerp_gap = max(lerp_gap, float(np.abs(got - codec.decode(f.latent)).max()))
    # the latent lerp is a different surface: the check above tells the two apart
    assert lerp_gap > 1e-4 * diag


def test_frames_between_keys_mix_both_keys_captured_frames(character):
    z = character.all_latents()
    p = Player(character, fps=2.5 * character.fps, motion="run")
    p.request("dance_a")
    seen_four = False
    for _ in range(120):
        f = p.step()
        assert 1 <= len(f.mix_nodes) <= 4 and np.isclose(f.mix_weights.sum(), 1.0)
        assert np.allclose(f.latent, f.mix_weights @ z[f.mix_nodes], atol=1e-5)
        want = character.codec.decode_mix(z[f.mix_nodes], f.mix_weights)
        assert np.allclose(_centred(character, f), want, atol=1e-5)
        seen_four |= len(f.mix_nodes) == 4
    assert seen_four  # an in-between frame of two blend keys mixes four captured frames


def test_interpolation_strip_uses_the_codec_blend(character):
    from dynsurf.view import offline

    za, zb = character.latents["walk"][0], character.latents["jump"][10]
    pair = np.stack([za, zb])[None].astype(np.float32)
    half = np.array([[0.5, 0.5]])
    bone = character.codec.decode_mix(pair, half)[0]
    lerp = Codec.decode_mix(character.codec, pair, half)[0]
    assert np.abs(bone - lerp).max() > 0  # the strip's middle figure is the bone blend
    calls: list[np.ndarray] = []
    original = type(character.codec).decode_mix

    def spy(self: Codec, latents: np.ndarray, weights: np.ndarray) -> np.ndarray:
        calls.append(np.asarray(weights))
        return original(self, latents, weights)

    type(character.codec).decode_mix = spy  # observe the real method, not a fake
    try:
        img = offline.interpolation_strip(character, ("walk", 0), ("jump", 10), steps=3,
                                          size=(160, 60))
    finally:
        type(character.codec).decode_mix = original
    assert img.shape[:2] == (60, 160)
    assert len(calls) == 1 and np.allclose(calls[0][:, 1], [0.0, 0.5, 1.0])


def test_steered_frames_are_bone_blends_of_the_family_members(character: Character) -> None:
    """Steering mixes two members' captured frames through the skin's bone blend too."""
    fam = character.graph.families[0]
    p = Player(character, fps=60.0, motion=fam.members[0])
    p.steer(0.5 * sum(fam.speed_range), 0.0)
    frames = [p.step() for _ in range(61)]
    f = frames[-1]  # between keys: both keys' frames, two members each
    assert f.family == fam.name and len(f.mix_nodes) > 2
    assert {character.graph.motion_of(int(n)) for n in f.mix_nodes} == set(fam.members)
    z = character.all_latents()
    want = character.codec.decode_mix(z[f.mix_nodes], f.mix_weights)
    np.testing.assert_allclose(_centred(character, f), want, atol=2e-4)
    lerp = character.codec.decode(np.asarray(f.latent)[None])[0]
    assert float(np.abs(want - lerp).max()) > 1e-4  # not the decode of the lerped latent
