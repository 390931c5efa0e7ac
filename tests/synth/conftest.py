"""A small real Character for the synthesis tests: the low-res sample -> PCA codec -> motion
graph -> bundle, built once per session through the library calls the CLI uses."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def sample_model_and_graph(low_res_sample: Path, tmp_path_factory: pytest.TempPathFactory
                           ) -> tuple[Path, Path]:
    from dynsurf.codec.base import FitConfig
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model

    root = tmp_path_factory.mktemp("synth")
    model = train_model(low_res_sample, root / "model", codec_name="pca",
                        config=FitConfig(latent_dim=32, seed=0))
    graph = save_graph(build_graph(open_input(model)).graph, root / "graph")
    return Path(model), Path(graph)


@pytest.fixture(scope="session")
def sample_character(sample_model_and_graph: tuple[Path, Path],
                     tmp_path_factory: pytest.TempPathFactory) -> Path:
    from dynsurf.bundle import build_bundle

    model, graph = sample_model_and_graph
    return build_bundle(model, graph, tmp_path_factory.mktemp("char") / "sample.character")
