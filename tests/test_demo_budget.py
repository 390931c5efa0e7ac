"""The demo's model stage keeps its stated budget whatever the load: the fit stops once the
next sweep plus the work after the last sweep would end past it (measured as it goes, so a
loaded machine stops sooner), keeping the best sweep so far. It took 162 s of a "2 min"
budget on a loaded machine, because the codec only checks its clock before a sweep and
then finalises, encodes and writes."""

from __future__ import annotations

from pathlib import Path

import pytest

from dynsurf.demo import DemoConfig, Reporter, StageBudget, _BudgetReached, train_in_budget


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _sweeps_until_stop(budget_s: float, sweep_s: list[float], tail: float = 3.0) -> int:
    clock = Clock()
    b = StageBudget(budget_s, tail_sweeps=tail, clock=clock)
    for n, s in enumerate(sweep_s, start=1):
        clock.t += s
        try:
            b.after_sweep()
        except _BudgetReached:
            assert b.stopped
            return n
    assert not b.stopped
    return len(sweep_s)


def test_budget_stops_before_a_sweep_and_the_tail_would_overrun() -> None:
    # 5 s sweeps, 45 s: after sweep k the stage is at 5k s; it goes on while 5k + 5 + 15 <= 45,
    # so it stops after the 6th, and the tail (3 sweeps' worth) ends the stage at 45 s
    assert _sweeps_until_stop(45.0, [5.0] * 20) == 6
    assert _sweeps_until_stop(45.0, [5.0] * 20, tail=2.0) == 7
    # the same budget on a machine four times as loaded: 20 s sweeps stop after the first
    assert _sweeps_until_stop(45.0, [20.0] * 20) == 1
    # the load grows mid-fit: the slower of the last two sweeps is the estimate
    assert _sweeps_until_stop(45.0, [4.0, 4.0, 9.0, 4.0, 4.0]) == 3
    # a generous budget never stops the fit (it ends on the codec's own terms)
    assert _sweeps_until_stop(600.0, [5.0] * 8) == 8


@pytest.mark.slow
def test_a_stop_at_the_budget_is_a_finished_model_not_an_interruption(
        low_res_sample: Path, tmp_path: Path) -> None:
    from dynsurf.demo import _training_interrupted
    from dynsurf.model.store import read_model_json

    # an enormous tail estimate: whatever the machine, the first sweep is the last that fits
    # (the codec's own clock, the same 30 s, does not stop it first)
    c = DemoConfig(out=tmp_path, quick=True, minutes=0.5).resolved()
    train_in_budget(low_res_sample, tmp_path / "model", c, Reporter(), tail_sweeps=1e6)
    t = read_model_json(tmp_path / "model")["training"]
    assert t["sweeps"] == 1 and t["stopped"] == "minutes" and t["stopped_by"] == "dynsurf demo"
    assert t["budget_s"] == pytest.approx(30.0) and not t["interrupted"]
    assert not _training_interrupted(tmp_path / "model")  # the next demo run reuses it


def test_a_stage_past_its_budget_says_so() -> None:
    """Where one sweep and the finalisation alone take longer (a heavily loaded machine),
    the overrun is reported rather than passed over."""
    from dynsurf.demo import StageResult

    def r(seconds: float, status: str = "built") -> StageResult:
        return StageResult("model", Path("m"), status, seconds, "", 30.0, 45.0)

    assert r(190.0).over_budget and not r(46.0).over_budget
    assert not r(190.0, "cached").over_budget
    assert not StageResult("graph", Path("g"), "built", 500.0).over_budget


@pytest.mark.slow
def test_a_budget_shorter_than_one_sweep_is_kept_by_the_codec(
        low_res_sample: Path, tmp_path: Path) -> None:
    """Regression (issue 16): the stage took 193 s of its 45 s budget on a loaded machine,
    since one sweep and the max-error scan could not be cut. The budget's end is the codec's
    deadline (`FitConfig.deadline`): a budget that ends before the first sweep does gives a
    finished model of the initial skin at the RMS latent size, the cut recorded."""
    import numpy as np

    from dynsurf.demo import _training_interrupted
    from dynsurf.model.store import load_model, read_model_json

    c = DemoConfig(out=tmp_path, quick=True, minutes=1e-6).resolved()
    train_in_budget(low_res_sample, tmp_path / "model", c, Reporter(), tail_sweeps=0.0)
    t = read_model_json(tmp_path / "model")["training"]
    assert t["sweeps"] == 0 and t["stopped"] == "minutes" and not t.get("interrupted")
    assert t["max_error_cut"] is True and t["stopped_by"] == "dynsurf demo"
    assert t["budget_s"] == pytest.approx(60e-6)
    assert not _training_interrupted(tmp_path / "model")
    m = load_model(tmp_path / "model")
    name = m.motion_names[0]
    out = m.codec.decode(m.latents[name][:3])
    assert out.shape == (3, m.codec.num_vertices, 3) and np.isfinite(out).all()
