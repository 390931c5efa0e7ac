"""The Player library given hostile arguments: non-integral nodes, paths whose length
overflows (tiny synthetic character, no real capture)."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.errors import InputError
from dynsurf.synth.path_follow import Polyline
from tests.view import test_render_probes as probes

pytestmark = pytest.mark.slow

idle_walk = probes.idle_walk


@pytest.mark.parametrize("node", [1.7, float("nan"), True, "3", None])
def test_request_frame_refuses_what_is_not_a_whole_node_number(idle_walk, node):
    from dynsurf.bundle import load_character
    from dynsurf.synth.player import Player

    p = Player(load_character(idle_walk))
    with pytest.raises(InputError, match="node"):
        p.request_frame(node)
    assert p.requested_motion is None  # nothing was half-requested


def test_request_frame_takes_numpy_integers(idle_walk):
    from dynsurf.bundle import load_character
    from dynsurf.synth.player import Player

    p = Player(load_character(idle_walk))
    p.request_frame(np.int64(70))
    assert p.requested_motion == "walk"


def test_a_path_whose_length_overflows_is_refused():
    with pytest.raises(InputError, match="too large"):
        Polyline(np.array([[0.0, 0.0], [1e308, -1e308]]))
