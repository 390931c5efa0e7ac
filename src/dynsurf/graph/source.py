"""The graph build's input adapter: a Model or a Dataset directory opened once as a
`GraphInput` (named motions of centred frames, their roots, the content hash the graph
records). The pipeline (graph/build.py) sees only this record, never the stores."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from dynsurf.codec.decoded_frames import DecodedFrames
from dynsurf.identity import identify, model_content_hash

__all__ = ["GraphInput", "open_input"]


@dataclass
class GraphInput:
    """What a graph is built from: named motions of centred frames."""

    kind: str  # "model" or "dataset"
    path: Path
    name: str
    motions: list[str]
    frames: list[int]
    fps: float
    num_vertices: int
    topology_hash: str
    content_hash: str
    read: Callable[[str], np.ndarray]  # motion -> (T, N, 3) frames (may be memory-mapped)
    extra: dict[str, Any] = field(default_factory=dict)
    roots: Callable[[str], np.ndarray] | None = None  # motion -> (T, 3) root (None: unknown)
    up_axis: str = "y"

    def motion_vertices(self) -> Iterator[np.ndarray]:
        """Each motion's centred vertices `(T, N, 3)` float32 in motion order, one at a time."""
        for m in self.motions:
            yield self.read(m)


def open_input(path: str | Path) -> GraphInput:
    """A Model directory (model.json) or a Dataset directory (dataset.json), opened once; its
    kind and content hash come from `dynsurf.identity`. A model's frames are its decoded
    latents `(T, N, 3)` float32, a dataset's its centred vertices (memory-mapped)."""
    path = Path(path)
    if identify(path, ("model", "dataset")) == "model":
        from dynsurf.model.store import load_model

        model = load_model(path)
        names = list(model.motion_names)

        def decode(m: str) -> np.ndarray:
            # decoded block by block as the features read it, not whole (they list every
            # motion at once); it stands in for the (T, N, 3) array in all the graph does
            # with one: shape, len, slicing and np.asarray
            return cast(np.ndarray, DecodedFrames(model.codec, model.latents[m]))

        ds_meta = model.meta.get("dataset", {})
        ds_name = ds_meta.get("name", path.name) if isinstance(ds_meta, dict) else str(ds_meta)
        return GraphInput(
            "model", path, path.name, names,
            [int(model.latents[m].shape[0]) for m in names], model.fps, model.num_vertices,
            model.topology_hash, model_content_hash(path), decode,
            {"codec": model.codec_name, "dataset": ds_name},
            lambda m: model.roots[m], model.up_axis,
        )
    from dynsurf.data.dataset import Dataset

    ds = Dataset.open(path)
    return GraphInput(
        "dataset", path, ds.name, list(ds.motion_names),
        [s.frames for s in ds.meta.motions], ds.fps, ds.num_vertices, ds.topology_hash,
        ds.content_hash(), lambda m: ds.motion(m).vertices,
        roots=lambda m: ds.motion(m).root, up_axis=ds.meta.up_axis,
    )
