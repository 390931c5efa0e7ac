"""Artifacts written by the previous format keep loading (issue 17: "old files keep
loading"): tests/data/previous_format holds a dataset, model, graph and character bundle
written by dynsurf before the typed manifests, with the motion list under `sequences` in
dataset.json and model.json and the bundle's capture rate in three copies."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from dynsurf.bundle import check_graph_matches, load_character
from dynsurf.bundle import describe as describe_character
from dynsurf.data.dataset import Dataset
from dynsurf.graph.store import load_graph
from dynsurf.identity import kind_of
from dynsurf.model.store import load_model
from dynsurf.synth.player import Player

OLD = Path(__file__).parent / "data" / "previous_format"
MOTIONS = ["walk", "run"]


@pytest.fixture
def old(tmp_path: Path) -> Path:
    """A copy (a reader must never need to write, but the originals stay untouched anyway)."""
    return Path(shutil.copytree(OLD, tmp_path / "old"))


def _json(path: Path) -> dict:
    return json.loads(path.read_text())


def test_the_fixtures_are_the_previous_format() -> None:
    """What the loading tests below rely on: the lists under `sequences`, three rates."""
    assert [s["name"] for s in _json(OLD / "dataset" / "dataset.json")["sequences"]] == MOTIONS
    assert [s["name"] for s in _json(OLD / "model" / "model.json")["sequences"]] == MOTIONS
    ch = _json(OLD / "old.character" / "character.json")
    graph = _json(OLD / "old.character" / "graph" / "graph.json")
    assert ch["fps"] == ch["graph"]["fps"] == graph["fps"] == 30.0


def test_a_previous_dataset_and_model_load(old: Path) -> None:
    ds = Dataset.open(old / "dataset")
    assert ds.motion_names == MOTIONS and ds.fps == 30.0 and ds.num_vertices == 16
    assert [m.frames for m in ds.meta.motions] == [36, 36]
    model = load_model(old / "model")
    assert model.motion_names == MOTIONS and model.fps == 30.0
    assert [m.frames for m in model.meta.motions] == [36, 36]
    assert model.frame_offsets() == {"walk": 0, "run": 36}
    model.check_dataset(ds)  # same mesh: no TopologyMismatchError
    # the model decodes its own dataset's frames (pca, d = 3, of a two-motion ripple)
    truth = np.asarray(ds.motion("run").vertices[10], np.float32)
    got = model.codec.decode(model.latents["run"][10:11])[0]
    diag = float(np.linalg.norm(truth.max(0) - truth.min(0)))
    assert float(np.abs(got - truth).max()) < 0.05 * diag


def test_a_previous_graph_loads_and_matches_its_model(old: Path) -> None:
    graph = load_graph(old / "graph")
    assert graph.motions == MOTIONS and graph.fps == 30.0 and graph.num_nodes == 72
    check_graph_matches(load_model(old / "model"), graph, old / "graph")


def test_a_previous_bundle_with_three_rates_loads_and_plays(old: Path) -> None:
    path = old / "old.character"
    assert kind_of(path) == "character"
    ch = load_character(path)
    assert ch.motions == MOTIONS and ch.fps == 30.0 and ch.graph.fps == 30.0
    assert ch.frame_offsets() == {"walk": 0, "run": 36}
    assert describe_character(path)["fps"] == 30.0
    player = Player(ch, fps=60)
    frames = [player.step() for _ in range(10)]
    assert [f.motion for f in frames] == ["walk"] * 10
    assert all(f.vertices.shape == (16, 3) and np.isfinite(f.vertices).all() for f in frames)
    # 60 fps output of 30 fps capture: the 10 frames span 5 captured ones
    assert frames[-1].time == pytest.approx(9 / 60)
