"""The explicit contracts (dynsurf.contracts) and the one home of artifact identity
(dynsurf.identity): loaded artifacts satisfy the protocols, the Player depends on nothing
else, the four artifact kinds are told apart in one place, and a bundle opens each of its
inputs once. All on the tiny synthetic pipeline of tests/_artifacts.py (well under a
second per build)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dynsurf.bundle import Character, build_bundle, load_character
from dynsurf.codec.base import Codec
from dynsurf.contracts import Decoder, PlayableCharacter, PlayableGraph
from dynsurf.errors import FormatError, InputError
from dynsurf.graph.motion_graph import MotionGraph
from dynsurf.graph.store import load_graph
from dynsurf.identity import KINDS, MANIFESTS, identify, kind_of, model_content_hash
from dynsurf.model.store import Model, load_model
from dynsurf.synth.player import Player
from tests._artifacts import Artifacts, build_artifacts


@pytest.fixture(scope="module")
def art(tmp_path_factory: pytest.TempPathFactory) -> Artifacts:
    return build_artifacts(tmp_path_factory.mktemp("contracts"))


# mypy checks these assignments when tests are type-checked: the implementations satisfy
# the protocols statically, not only by attribute names at run time
def _as_character(c: Character) -> PlayableCharacter:
    return c


def _as_graph(g: MotionGraph) -> PlayableGraph:
    return g


def _as_decoder(c: Codec) -> Decoder:
    return c


def test_a_loaded_character_its_graph_and_codec_meet_the_contracts(art: Artifacts) -> None:
    ch = load_character(art.character)
    assert isinstance(_as_character(ch), PlayableCharacter)
    assert isinstance(_as_graph(ch.graph), PlayableGraph)
    assert isinstance(_as_decoder(ch.codec), Decoder)
    assert not isinstance(load_model(art.model), PlayableCharacter)  # a model has no graph


@dataclass
class _ModelCharacter:
    """A second, independent implementation of PlayableCharacter: a model and its graph
    straight from their directories, no bundle written."""

    model: Model
    graph: MotionGraph

    @property
    def path(self) -> Path:
        return self.model.path

    @property
    def meta(self) -> Mapping[str, Any]:
        return self.model.meta

    @property
    def motions(self) -> list[str]:
        return self.model.motion_names

    @property
    def faces(self) -> np.ndarray:
        return self.model.faces

    @property
    def fps(self) -> float:
        return self.model.fps

    @property
    def up_axis(self) -> str:
        return self.model.up_axis

    @property
    def units(self) -> str:
        return self.model.units

    @property
    def num_vertices(self) -> int:
        return self.model.num_vertices

    @property
    def latent_dim(self) -> int:
        return self.model.latent_dim

    @property
    def codec(self) -> Decoder:
        return self.model.codec

    @property
    def latents(self) -> dict[str, np.ndarray]:
        return self.model.latents

    @property
    def roots(self) -> dict[str, np.ndarray]:
        return self.model.roots

    def frame_offsets(self) -> dict[str, int]:
        return self.model.frame_offsets()

    def frames(self, motion: str) -> int:
        return int(self.model.latents[motion].shape[0])

    def all_latents(self) -> np.ndarray:
        return self.model.all_latents()

    def all_roots(self) -> np.ndarray:
        return np.concatenate([self.model.roots[m] for m in self.motions], axis=0)


def test_the_player_needs_only_the_contract(art: Artifacts) -> None:
    """The Player plays any PlayableCharacter: one assembled from the model and graph
    directories gives exactly the frames of the bundle built from them."""
    other = _ModelCharacter(load_model(art.model), load_graph(art.graph))
    assert isinstance(other, PlayableCharacter)
    players = [Player(other), Player(load_character(art.character))]
    for p in players:
        p.request("run")
    for _ in range(90):
        a, b = (p.step() for p in players)
        assert (a.motion, a.state, a.node) == (b.motion, b.state, b.node)
        np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-5)
    assert players[0].current_motion == "run"


# ---------------------------------------------------------------------------- identity
def test_kind_of_tells_the_four_artifacts_apart(art: Artifacts, tmp_path: Path) -> None:
    for kind in (k for k in KINDS if k != "rig"):  # a rig needs a fitter: tests/rig
        assert kind_of(art.of(kind)) == kind
        assert identify(art.of(kind)) == kind
        assert (art.of(kind) / MANIFESTS[kind]).is_file()
    assert kind_of(tmp_path) is None
    assert kind_of(art.model, ("dataset", "graph")) is None
    assert identify(art.model, ("model", "dataset")) == "model"


def test_identify_has_one_error_for_missing_and_one_for_wrong_kind(
        art: Artifacts, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file or directory") as e:
        identify(tmp_path / "missing", ("model", "dataset"))
    assert str(tmp_path / "missing") in str(e.value)
    with pytest.raises(FormatError, match=r"not a dynsurf model or dataset \(no model\.json "
                                          r"or dataset\.json\); try this"):
        identify(art.graph, ("model", "dataset"), hint="try this")


def test_every_site_asks_identity(art: Artifacts, tmp_path: Path) -> None:
    """graph's input, the viewer's source and `info` refuse the same things the same way."""
    from dynsurf.commands.info import describe
    from dynsurf.graph.build import open_input
    from dynsurf.view.viewer_source import open_source

    wrong = {open_input: art.character, open_source: art.model, describe: tmp_path}
    opener: Callable[[Path], object]
    for opener, path in wrong.items():
        with pytest.raises(FormatError, match=f"{path}: not a dynsurf "):
            opener(path)
        with pytest.raises(InputError, match="no such file or directory"):
            opener(tmp_path / "missing")
    assert describe(art.character)["kind"] == "character"
    assert open_input(art.dataset).kind == "dataset"


def test_the_model_content_hash_is_the_one_a_graph_records(art: Artifacts) -> None:
    from dynsurf.graph.build import open_input

    h = model_content_hash(art.model)
    assert len(h) == 16 and h == open_input(art.model).content_hash
    assert load_graph(art.graph).meta["source"]["content_hash"] == h


# ---------------------------------------------------------------------------- bundle
def test_build_bundle_opens_the_model_and_the_graph_once(
        art: Artifacts, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """It opened the model three times (once itself, once more through graph.build's
    open_input only to hash it) and read graph.json twice (once raw). The real loaders
    run; they are only counted."""
    import dynsurf.bundle
    import dynsurf.graph.graph_file
    import dynsurf.model.store

    calls = {"model": 0, "graph.json": 0}
    real_load, real_read = dynsurf.model.store.load_model, dynsurf.graph.graph_file.read_manifest

    def counted_load(path: str | Path) -> Model:
        calls["model"] += 1
        return real_load(path)

    def counted_read(path: str | Path) -> dict[str, Any]:
        calls["graph.json"] += 1
        return real_read(path)

    monkeypatch.setattr(dynsurf.model.store, "load_model", counted_load)
    monkeypatch.setattr(dynsurf.bundle, "load_model", counted_load, raising=False)
    monkeypatch.setattr(dynsurf.graph.graph_file, "read_manifest", counted_read)
    build_bundle(art.model, art.graph, tmp_path / "c.character")
    assert calls == {"model": 1, "graph.json": 1}
    assert load_character(tmp_path / "c.character").motions == ["walk", "run"]


def test_the_shipped_codec_files_are_the_models(art: Artifacts) -> None:
    model_files = sorted(p.relative_to(art.model) for p in (art.model / "codec").rglob("*"))
    bundle_files = sorted(p.relative_to(art.character)
                          for p in (art.character / "codec").rglob("*"))
    assert model_files == bundle_files and model_files
    for rel in model_files:
        if (art.model / rel).is_file():
            assert (art.model / rel).read_bytes() == (art.character / rel).read_bytes()


def test_a_motion_named_allow_pickle_survives_the_whole_pipeline(tmp_path: Path) -> None:
    """np.savez(path, **arrays) takes an array named `allow_pickle` for its keyword and drops
    it: the model's and the bundle's latents and roots lost that motion, and loading them
    failed ("no array 'allow_pickle'")."""
    from dynsurf.codec.base import FitConfig
    from dynsurf.data.dataset import Dataset
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model
    from tests._artifacts import grid_mesh, wave

    base, faces = grid_mesh()
    with Dataset.build(tmp_path / "ds", faces, len(base), fps=30.0) as ds:
        for name, freq in (("allow_pickle", 1.0), ("run", 2.0)):
            ds.append_motion(name, wave(base, 60, freq), np.zeros((60, 3), np.float32))
    model = train_model(tmp_path / "ds", tmp_path / "model", codec_name="pca",
                        config=FitConfig(latent_dim=4, seed=0))
    assert sorted(load_model(model).latents) == ["allow_pickle", "run"]
    graph = save_graph(build_graph(open_input(model)).graph, tmp_path / "graph")
    ch = load_character(build_bundle(model, graph, tmp_path / "c.character"))
    assert ch.motions == ["allow_pickle", "run"]
    assert ch.latents["allow_pickle"].shape == (60, 4)
    assert ch.roots["allow_pickle"].shape == (60, 3)
