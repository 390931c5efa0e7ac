"""Geometry the viewer needs besides the mesh: up axis, ground, motion colours, paths.

Pure numpy, no server: the pieces of the viewer that can be tested without a browser."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from dynsurf.data.axes import up_index
from dynsurf.palette import UNKNOWN_COLOUR, MotionLabel, frame_colour, motion_colour
from dynsurf.synth.root_motion import from_ground, to_ground
from dynsurf.synth.ui_rules import CIRCLE_DRAWN_POINTS, LAP_POINTS

_AXES = "xyz"
UpDirection = Literal["+x", "+y", "+z"]
GridPlane = Literal["yz", "xz", "xy"]
#: by up axis index: viser's up direction and the plane of the ground grid
_UP_DIRECTIONS: tuple[UpDirection, UpDirection, UpDirection] = ("+x", "+y", "+z")
_GRID_PLANES: tuple[GridPlane, GridPlane, GridPlane] = ("yz", "xz", "xy")


def motion_colours(motions: list[str]) -> dict[str, np.ndarray]:
    """One RGB colour `(3,)` (floats 0..255) per motion, in order: the offline renderer's palette,
    so the viewer and `dynsurf render` videos colour a motion alike."""
    return {m: 255.0 * motion_colour(i).astype(np.float64) for i, m in enumerate(motions)}


def frame_rgb8(frame: MotionLabel, colours: dict[str, np.ndarray]) -> tuple[int, int, int]:
    """The mesh colour of a frame as viser takes it, 8-bit RGB: `palette.frame_colour` (its
    motion's colour, blends mixed by weight) of the 0..255 `colours` of `motion_colours`,
    rounded. -> `(3,)` uint8."""
    c = frame_colour(frame, colours, unknown=255.0 * UNKNOWN_COLOUR)
    r, g, b = (int(round(float(x))) for x in c)
    return (r, g, b)


def mesh_vertices(vertices: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """World vertices `(N, 3)` as the viewer sends them: float32, relative to `anchor` `(3,)`
    (the character's root on the ground), which travels as the mesh node's position.
    -> `(N, 3)` float32."""
    return (np.asarray(vertices, dtype=np.float64) - np.asarray(anchor, np.float64)).astype(
        np.float32)


@dataclass(frozen=True)
class Ground:
    """The scene's up axis and ground plane, sized to the character."""

    up: int  # index of the up axis (0, 1, 2)
    height: float  # ground level along the up axis
    size: float  # the character's height, the scene's unit of scale

    @classmethod
    def from_vertices(cls, vertices: np.ndarray, up_axis: str) -> Ground:
        """Ground under the feet of a first frame `(N, 3)`; `up_axis` is "x", "y" or "z"."""
        up = up_index(up_axis)
        v = np.asarray(vertices, dtype=np.float64)
        lo, hi = float(v[:, up].min()), float(v[:, up].max())
        size = max(hi - lo, 1e-6)
        return cls(up=up, height=lo, size=size)

    @property
    def horizontal(self) -> tuple[int, int]:
        """Indices of the two ground axes, in xyz order."""
        a, b = (i for i in range(3) if i != self.up)
        return a, b

    @property
    def up_direction(self) -> UpDirection:
        return _UP_DIRECTIONS[self.up]

    @property
    def grid_plane(self) -> GridPlane:
        """The two ground axes, in xyz order."""
        return _GRID_PLANES[self.up]

    @property
    def cell_size(self) -> float:
        """A round grid cell about a quarter of the character's height (0.5 m for a human)."""
        raw = self.size / 4.0
        p = 10.0 ** np.floor(np.log10(raw))
        return float(min((1.0, 2.0, 5.0, 10.0), key=lambda m: abs(m * p - raw)) * p)

    @property
    def axis(self) -> str:
        return _AXES[self.up]

    def to_ground(self, points: np.ndarray) -> np.ndarray:
        """World points `(..., 3)` -> ground coordinates `(..., 2)`, the Player's convention
        for paths (`dynsurf.synth.root_motion.to_ground`)."""
        return to_ground(points, self.axis)

    def to_world(self, ground_xy: np.ndarray, lift: float = 0.0) -> np.ndarray:
        """Ground coordinates `(..., 2)` -> world points `(..., 3)` at ground level + lift."""
        g = np.asarray(ground_xy, dtype=np.float64)
        return from_ground(g, self.axis, np.full(g.shape[:-1], self.height + lift))

    def hit(self, origin: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
        """Where a ray (`origin`, `direction`, each `(3,)`) meets the ground plane, a point
        `(3,)`; None if it points away or runs parallel."""
        o = np.asarray(origin, dtype=np.float64)
        d = np.asarray(direction, dtype=np.float64)
        if abs(d[self.up]) < 1e-9:
            return None
        t = (self.height - o[self.up]) / d[self.up]
        if t <= 0:
            return None
        return o + t * d


def circle_path(centre: np.ndarray, radius: float,
                points: int = CIRCLE_DRAWN_POINTS) -> np.ndarray:
    """A closed circle `(points, 2)` (first point repeated last) around `centre` `(2,)`, for
    drawing."""
    return circle_arc(centre, radius, 0.0, 2.0 * np.pi, points)


def circle_arc(
    centre: np.ndarray, radius: float, start: float, sweep: float, points: int = LAP_POINTS
) -> np.ndarray:
    """Points `(points, 2)` of a counter-clockwise arc around `centre` `(2,)` from angle
    `start` over `sweep` rad."""
    angle = start + np.linspace(0.0, sweep, points)
    return np.asarray(centre, np.float64) + radius * np.stack([np.cos(angle), np.sin(angle)], 1)


def path_segments(points_world: np.ndarray) -> np.ndarray:
    """Consecutive points `(K, 3)` -> line segments `(K-1, 2, 3)` for drawing."""
    p = np.asarray(points_world, dtype=np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)
