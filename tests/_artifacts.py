"""A tiny synthetic character pipeline (dataset -> pca model -> graph -> character) built
through the same library calls the CLI uses, in well under a second: no real capture needed."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Artifacts:
    dataset: Path
    model: Path
    graph: Path
    character: Path
    capture: Path  # one sequence as an .npz capture file (an `import` input)

    def of(self, kind: str) -> Path:
        return {"dataset": self.dataset, "model": self.model, "graph": self.graph,
                "character": self.character}[kind]


def grid_mesh(n: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """An n x n grid of vertices 0.1 apart in the z = 0 plane, two triangles per cell."""
    xs, ys = np.meshgrid(np.arange(n), np.arange(n))
    base = np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], 1).astype(np.float32) * 0.1
    faces = [[i * n + j, i * n + j + 1, i * n + j + n] for i in range(n - 1) for j in range(n - 1)]
    faces += [[i * n + j + 1, i * n + j + n + 1, i * n + j + n]
              for i in range(n - 1) for j in range(n - 1)]
    return base, np.asarray(faces, np.int32)


def wave(base: np.ndarray, frames: int, freq: float, fps: float = 30.0) -> np.ndarray:
    """The grid rippling: a travelling sine wave in z (a periodic, cyclic motion)."""
    t = np.arange(frames)[:, None] / fps
    v = np.repeat(base[None], frames, 0).copy()
    v[:, :, 2] = 0.05 * np.sin(2 * np.pi * freq * t + base[None, :, 0] * 3)
    return v


def build_artifacts(root: Path) -> Artifacts:
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.data.dataset import Dataset
    from dynsurf.data.formats import write_sequence
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model

    root.mkdir(parents=True, exist_ok=True)
    base, faces = grid_mesh()
    with Dataset.build(root / "ds", faces, len(base), fps=30.0) as ds:
        for name, freq in (("walk", 1.0), ("run", 2.0)):
            ds.append_motion(name, wave(base, 60, freq), np.zeros((60, 3), np.float32))
    model = train_model(root / "ds", root / "model", codec_name="pca",
                        config=FitConfig(latent_dim=4, seed=0))
    graph = save_graph(build_graph(open_input(model)).graph, root / "graph")
    character = build_bundle(model, graph, root / "c.character")
    capture = root / "capture.npz"
    write_sequence(capture, wave(base, 20, 1.5), faces, "npz", fps=30.0)
    return Artifacts(root / "ds", Path(model), Path(graph), Path(character), capture)


def copy_artifact(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, symlinks=True)
    return dst
