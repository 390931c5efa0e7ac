"""The up axis, in one place: its names, its parser and its coordinate index.

Datasets, models and bundles record the up axis as "x", "y" or "z" (`UP_AXES`, from
`dynsurf.values`); every
consumer that turns that name into a coordinate (root motion, the viewer's ground, the
renderer's y-up rotation) goes through `up_index`, so all refuse a bad name alike."""

from __future__ import annotations

import numpy as np

from dynsurf.values import UP_AXES, check_up_axis

__all__ = ["UP_AXES", "parse_up_axis", "to_y_up", "up_index"]


def parse_up_axis(value: str) -> str:
    """"x", "y" or "z" from `value` (case and a leading "+" ignored), else one clear error
    (`values.check_up_axis`, the one spec of an up axis)."""
    axis = value.lstrip("+").lower() if isinstance(value, str) else value
    if axis not in UP_AXES:
        check_up_axis(value)
    return str(axis)


def up_index(up_axis: str) -> int:
    """Coordinate index of the up axis: 0, 1 or 2 for "x", "y", "z"."""
    return UP_AXES.index(parse_up_axis(up_axis))


#: rotations taking x-up, y-up and z-up world coordinates to y-up ones
_TO_Y_UP = (
    np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], np.float64),
    np.eye(3, dtype=np.float64),
    np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], np.float64),
)


def to_y_up(up_axis: str) -> np.ndarray:
    """Rotation (3, 3) taking world coordinates with `up_axis` up to coordinates with y up."""
    return _TO_Y_UP[up_index(up_axis)].copy()
