"""The contracts the Player, the viewer, the renderer and the exporters rely on, as
`typing.Protocol`s: what they read from a loaded character (`PlayableCharacter`), from its
motion graph (`PlayableGraph`) and from its codec (`Decoder`).

The implementations are `dynsurf.bundle.Character` (a loaded bundle),
`dynsurf.graph.motion_graph.MotionGraph` and every `dynsurf.codec.base.Codec`. mypy checks
that they satisfy these protocols (`dynsurf.bundle._meets_the_contract`), and
tests/test_contracts.py checks them at run time; a port of the Player to another language
(the web player, deploy/web/js/) implements the same members. Edges are
`dynsurf.graph.motion_graph.Edge` records; the meaning of a loop or transition edge (how its
blend frames are formed) is in docs/architecture.md.

This module sits between `graph` and `synth`: it imports only numpy and the graph's edge
records, so the Player (synth) and everything above it can name these types without
importing the bundle."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dynsurf.graph.motion_graph import Edge, EdgeArrays


@runtime_checkable
class Decoder(Protocol):
    """The codec surface a player uses: latents `(T, d)` float32 -> centred frames. Every
    `dynsurf.codec.base.Codec` is one (its `encode`/`fit`/`save` are the training side)."""

    @property
    def latent_dim(self) -> int:
        """d, the length of one latent code."""
        ...

    @property
    def num_vertices(self) -> int:
        """N, the vertices of each decoded frame."""
        ...

    def decode(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` (or `(d,)`) float32 -> centred frames `(T, N, 3)` (or `(N, 3)`)
        float32."""
        ...

    def decode_mix(self, latents: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """The codec's blend: latents `(T, M, d)` (or `(M, d)`) mixed by `weights (T, M)` (or
        `(M,)`, rows summing to one) -> centred frames `(T, N, 3)` (or `(N, 3)`) float32."""
        ...

    def nbytes(self) -> int:
        """Bytes of the decoder as it is stored (what a player loads besides the latents)."""
        ...


@runtime_checkable
class PlayableGraph(Protocol):
    """A motion graph's public API (docs/architecture.md, "Graph library API"): nodes are
    global frame indices, motions in dataset order, queries answered from precomputed
    next-hop tables."""

    @property
    def motions(self) -> list[str]:
        """Motion (motion) names, dataset order."""
        ...

    @property
    def frames(self) -> list[int]:
        """Frame count of each motion, in `motions` order."""
        ...

    @property
    def fps(self) -> float: ...

    @property
    def offsets(self) -> dict[str, int]:
        """First global node of each motion."""
        ...

    @property
    def num_nodes(self) -> int: ...

    @property
    def edges(self) -> EdgeArrays:
        """Every edge as parallel arrays `(E,)` (edge `e` is index `e`)."""
        ...

    @property
    def default_next(self) -> np.ndarray:
        """`(N,)` int64: the edge `next_frame(node)` returns."""
        ...

    @property
    def next_edge_table(self) -> np.ndarray:
        """`(N, M)` int64: first edge of the cheapest route from node into motion m, -1 none."""
        ...

    @property
    def meta(self) -> dict[str, Any]:
        """graph.json's build record (source, alpha, blend bounds, clips, reachability)."""
        ...

    def motion_of(self, node: int) -> str: ...

    def edge(self, e: int) -> Edge:
        """Edge number `e` as a record."""
        ...

    def next_frame(self, node: int) -> Edge:
        """The default continuation of `node`: always an edge (step, loop, or at the end of a
        non-cyclic clip its cheapest transition)."""
        ...

    def next_edge(self, node: int, target_motion: str) -> Edge:
        """First edge of the cheapest route from `node` into `target_motion` (its default
        continuation when it already plays it); `UnreachableError` when there is none."""
        ...

    def transition(self, node: int, target_motion: str) -> list[Edge]:
        """The whole cheapest route into `target_motion` ([] when already there)."""
        ...


@runtime_checkable
class PlayableCharacter(Protocol):
    """What the Player, the viewer, the offline renderer and the exporters read from a loaded
    character (`dynsurf.bundle.load_character`). Motions are in global node order: motion
    `m`'s frame `i` is node `frame_offsets()[m] + i`."""

    @property
    def path(self) -> Path:
        """Where the character was loaded from."""
        ...

    @property
    def meta(self) -> Mapping[str, Any]:
        """The checked character.json (name, codec, sizes, provenance): a typed manifest
        (`bundle.CharacterMeta`) that reads as the JSON object."""
        ...

    @property
    def motions(self) -> list[str]: ...

    @property
    def faces(self) -> np.ndarray:
        """`(F, 3)` int32 triangle vertex indices."""
        ...

    @property
    def fps(self) -> float:
        """Capture rate of the motions (frames per second)."""
        ...

    @property
    def up_axis(self) -> str:
        """The vertical axis: "x", "y" or "z"."""
        ...

    @property
    def units(self) -> str: ...

    @property
    def num_vertices(self) -> int: ...

    @property
    def latent_dim(self) -> int: ...

    @property
    def codec(self) -> Decoder: ...

    @property
    def latents(self) -> dict[str, np.ndarray]:
        """One `(T, d)` float32 array of latent codes per motion."""
        ...

    @property
    def roots(self) -> dict[str, np.ndarray]:
        """One `(T, 3)` float32 root trajectory per motion."""
        ...

    @property
    def graph(self) -> PlayableGraph: ...

    def frame_offsets(self) -> dict[str, int]:
        """Global node of each motion's first frame."""
        ...

    def frames(self, motion: str) -> int:
        """Frame count of `motion`."""
        ...

    def all_latents(self) -> np.ndarray:
        """`(total, d)` float32 latents in global node order."""
        ...

    def all_roots(self) -> np.ndarray:
        """`(total, 3)` float32 roots in global node order."""
        ...
