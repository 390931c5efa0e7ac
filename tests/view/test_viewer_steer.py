"""The viewer's Steer panel (view/viewer_steer.py) on a real character's Player: the sliders'
speed and heading reach `Player.steer`, moving a slider while steering re-steers, Stop stops;
a raw capture (no Player) gets no panel."""

from __future__ import annotations

from pathlib import Path

import pytest

from dynsurf.view.viewer import Viewer
from dynsurf.view.viewer_source import PlayerSource, open_source
from tests.view.conftest import free_port


@pytest.mark.slow
def test_steer_panel_drives_the_player(small_character: Path) -> None:
    source = open_source(small_character)
    assert isinstance(source, PlayerSource)
    v = Viewer(source, port=free_port())
    try:
        c = v.steer_controls
        assert c is not None
        player = source.player
        fam = player.families[0]
        lo, hi = fam.speed_range
        c.speed_slider.value = round(0.5 * (lo + hi), 2)
        c.heading_slider.value = 90.0
        c.toggle()
        assert c.active and c.steer_button.label == "Stop steering"
        frames = [source.step() for _ in range(60)]
        assert player.steering and frames[-1].family == fam.name
        assert player.heading == pytest.approx(90.0, abs=5.0)
        c.heading_slider.value = -90.0  # while steering, a slider move re-steers
        c._changed()
        for _ in range(90):
            source.step()
        assert player.heading == pytest.approx(-90.0, abs=5.0)
        c.speed_slider.value = 2 * hi  # outside the range: clamped, and the panel says so
        c.apply()
        assert "clamped" in c.readout.content
        c.toggle()  # Stop
        assert not c.active and c.readout.content == "stopped"
        after = [source.step() for _ in range(30)]
        # the sample cannot rest: it slows to its slowest member and stays in the family
        assert after[-1].family == fam.name and after[-1].motion == fam.members[0]
    finally:
        v.stop()


def test_no_steer_panel_without_a_player(low_res_sample: Path) -> None:
    v = Viewer(open_source(low_res_sample), port=free_port())
    try:
        assert v.steer_controls is None
    finally:
        v.stop()
