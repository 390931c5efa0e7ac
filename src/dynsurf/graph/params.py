"""The graph build's parameters: one frozen record with its checks and the rules derived from
it (blend windows in frames, the candidate rule). Recorded in graph.json; the work directory
of a tiled build is named after them (graph/workdir.py)."""

from __future__ import annotations

from dataclasses import dataclass

from dynsurf.errors import InputError

__all__ = ["MAX_BLEND_S", "GraphParams"]

MAX_BLEND_S = 60.0  # a blend window longer than a minute is not a transition


@dataclass(frozen=True)
class GraphParams:
    """Build parameters (recorded in graph.json as `params`): frozen, so what was checked is
    what is built."""

    alpha: float | None = None  # None: the median frame-to-frame similarity (see docs)
    blend_min: float = 0.33  # seconds
    blend_max: float = 2.0  # seconds
    vertices: int | None = None  # measure on a random subset of this many vertices
    seed: int = 0
    cyclic_factor: float = 2.0
    radius: int | None = None  # candidate neighbourhood in frames; None: max(2, b_min // 2)
    row_stride: int | None = None  # best target per clip of every k-th frame (0: off);
    # None: max(1, radius // 2)
    max_cost: float | None = None  # drop transitions whose C_d / C_l exceeds this
    exhaustive: bool = False  # DTW at every pair (small inputs only: for measuring)
    tile: int | None = None  # frames per tile side of the tiled build; 0: in memory; None:
    # in memory up to IN_MEMORY_FRAMES frames, else tiled with the largest tile under 1 GB
    families: dict[str, list[str]] | None = None  # declared motion families (--family);
    # None: found automatically (graph/families.py)

    def candidate_rule(self, b_min: int) -> tuple[int, int]:
        """(radius, row_stride) of the candidate rule for shortest windows of b_min frames."""
        radius = self.radius if self.radius is not None else max(2, b_min // 2)
        row_stride = (self.row_stride if self.row_stride is not None
                      else max(1, radius // 2))
        return radius, row_stride

    def check(self) -> None:
        """One InputError for the first value out of range (the build calls it first)."""
        if self.alpha is not None and not self.alpha > 0:
            raise InputError(f"alpha must be positive, got {self.alpha}")
        if not self.blend_min > 0:
            raise InputError(f"minimum blend length must be positive, got {self.blend_min} s")
        if self.blend_min > self.blend_max:
            raise InputError(
                f"minimum blend length ({self.blend_min} s) is larger than the maximum "
                f"({self.blend_max} s)"
            )
        if self.vertices is not None and self.vertices < 1:
            raise InputError(f"similarity vertex count must be at least 1, got {self.vertices}")
        if self.cyclic_factor <= 0:
            raise InputError(f"cyclic factor must be positive, got {self.cyclic_factor}")
        if self.tile is not None and self.tile < 0:
            raise InputError(f"tile must be 0 (in memory) or a positive frame count, got "
                             f"{self.tile}")

    def window_frames(self, fps: float) -> tuple[int, int]:
        """(b_min, b_max): the blend windows in frames at `fps`, at least 2 and b_min."""
        b_min = max(2, int(round(self.blend_min * fps)))
        b_max = max(b_min, int(round(self.blend_max * fps)))
        return b_min, b_max
