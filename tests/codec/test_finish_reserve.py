"""A deadline-bound dynsurf fit starts a step only when it and the finishing work after it
(quantising, the bone PCA, the round-trip errors, encoding) end by the deadline, each
estimated from this run's own measured durations (`FinishReserve`). Regression (issue 16):
the demo's 45 s model stage ended at 50.9 s at load 5, since the deadline was only read, so
everything after the step it passed in ran past it. A fake clock drives the rule here."""

from __future__ import annotations

import pytest

from dynsurf.codec.skin.reserve import SAFETY, FinishReserve


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def _reserve(deadline: float | None, clock: Clock) -> FinishReserve:
    r = FinishReserve(deadline, train_frames=400, val_frames=100, all_frames=500,
                      fit_frames=100, clock=clock)
    return r


def _run(r: FinishReserve, clock: Clock, kind: str, seconds: float) -> None:
    with r.timed(kind):
        clock.t += seconds


def test_the_finishing_work_is_scaled_from_this_runs_own_measurements() -> None:
    clock = Clock()
    r = _reserve(clock.t + 100.0, clock)
    _run(r, clock, "solve", 2.0)  # 0.02 s a fit frame
    _run(r, clock, "rest", 3.0)
    r.read_per_frame, r.pca_s, r.projection_s = 0.001, 0.5, 0.7
    r.encode_per_frame, r.decode_per_frame = 0.002, 0.004
    # the bone PCA of the 400 training and 100 validation frames: 500 x (0.02 + 0.001) plus
    # the rehearsed PCA scaled to 500 frames
    assert r.pca_estimate() == pytest.approx(500 * 0.021 + 0.5 * 5)
    # the errors of 500 frames (read, encode, decode), then encoding 500 (read, encode)
    assert r.post_estimate() == pytest.approx(0.7 + 500 * 0.007 + 500 * 0.003)
    quantise = 2.0 + 3.0
    assert r.finish_estimate() == pytest.approx(
        SAFETY * (quantise + r.pca_estimate() + r.post_estimate()))


def test_a_step_starts_only_when_it_and_the_finishing_work_end_in_time() -> None:
    clock = Clock()
    r = _reserve(clock.t + 60.0, clock)
    _run(r, clock, "solve", 1.0)
    _run(r, clock, "weights", 10.0)
    _run(r, clock, "rest", 2.0)
    finish = r.finish_estimate()
    left = 60.0 - 13.0
    # a 10 s weight update fits while 10 s + the finishing estimate are left, not after
    clock.t += left - 10.0 - finish - 0.01
    assert r.may_start("weights")
    clock.t += 0.02
    assert not r.may_start("weights")
    assert r.may_start("solve")  # a 1 s solve still fits
    assert not r.may_start("solve", "weights")
    # nothing measured yet of a kind: the longest step measured stands for it
    assert r.step_s("unknown") == pytest.approx(10.0)


def test_a_growing_load_is_seen_at_once() -> None:
    """The slower of a step's last two runs: after a slow run the estimate is the slow one,
    so a step doubled by a new load stops the fit a step earlier."""
    clock = Clock()
    r = _reserve(clock.t + 30.0, clock)
    for s in (1.0, 1.0, 3.0, 1.0):
        _run(r, clock, "weights", s)
    assert r.step_s("weights") == pytest.approx(3.0)
    _run(r, clock, "weights", 1.0)
    assert r.step_s("weights") == pytest.approx(1.0)


def test_the_scan_gets_the_deadline_less_the_errors_and_encoding() -> None:
    clock = Clock()
    r = _reserve(clock.t + 45.0, clock)
    r.projection_s = 2.0
    assert r.post_deadline() == pytest.approx(clock.t + 45.0 - SAFETY * 2.0)
    assert _reserve(None, clock).post_deadline() is None
    assert _reserve(None, clock).may_start("weights")  # no deadline: every step may start


def test_the_validation_pass_is_estimated_from_the_solve_rate_before_it_ran() -> None:
    clock = Clock()
    r = _reserve(clock.t + 45.0, clock)
    _run(r, clock, "weights", 10.0)  # the longest step: not the validation pass's estimate
    _run(r, clock, "solve", 1.0)
    assert r.step_s("val") == pytest.approx(100 * 1.0 / 100)
    _run(r, clock, "val", 0.4)
    assert r.step_s("val") == pytest.approx(0.4)
