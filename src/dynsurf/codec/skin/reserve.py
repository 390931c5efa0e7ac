"""The time a deadline-bound dynsurf fit keeps for the work it cannot cut (docs/demo.md).

A fit with a deadline (`FitConfig.deadline`) reads its clock between steps, and whatever
follows the last step it starts runs to its end: that step, then the finishing work --
quantising the skin (one bone solve and one rest update over the fit frames), every
training and validation frame's bones and their PCA, the round-trip errors of those
frames, encoding every frame of the dataset and writing. So a step starts only when it and
the finishing work both end by the deadline, each estimated from this run's own measured
durations on this machine now, never from constants measured elsewhere:

- a step (a bone solve, the weight update, the rest update): the slower of its last two
  runs (a growing load is seen); a step not yet run: the longest step measured so far;
- quantising: the last bone solve plus the last rest update (what `quantised_skin` runs);
- the bone PCA: the last solve's time per fit frame, plus reading a frame, times the
  training and validation frames, plus the PCA itself as rehearsed on the fit frames (`rehearsed`);
- errors and encoding: the encoder's set-up and the per-frame encode and decode times,
  rehearsed once on a few fit frames with a provisional codec of the largest latent size,
  plus reading each frame (the per-frame time of the fit's first scan of the frames);

all times `SAFETY` (the load may grow while the finishing runs). The max-error scan, which
may be cut, runs between the bone PCA and the errors: it is given the deadline less the
errors' and encoding's estimate (`post_deadline`), so it absorbs what the sweeps' estimate
missed."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

#: the estimates' safety factor: the load may grow while the finishing work runs, and the
#: rehearsal runs a few frames, where per-call overheads weigh less than in the real passes
SAFETY = 1.25


class FinishReserve:
    """Measured step durations of one fit and the finishing work they predict.

    `train_frames`, `val_frames` and `fit_frames` are the fit's frame counts; `all_frames`
    every frame the model will encode (the dataset's, held-out ones included). `deadline` is
    a `clock()` value (None: none; then every step may start). `clock` is injectable so the
    rule can be tested with a fake clock."""

    def __init__(self, deadline: float | None, *, train_frames: int, val_frames: int,
                 all_frames: int, fit_frames: int,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.deadline = deadline
        self.train_frames = int(train_frames)
        self.val_frames = int(val_frames)
        self.all_frames = max(int(all_frames), self.train_frames + self.val_frames)
        self.fit_frames = max(int(fit_frames), 1)
        self.clock = clock
        self.steps: dict[str, list[float]] = {}
        self.read_per_frame = 0.0  # seconds to read one frame (the first scan)
        self.pca_s = 0.0  # the PCA of the fit frames' bones, rehearsed
        self.projection_s = 0.0  # the encoder's set-up, rehearsed
        self.encode_per_frame = 0.0
        self.decode_per_frame = 0.0
        self.rehearsed = False

    @contextmanager
    def timed(self, kind: str) -> Iterator[None]:
        """Measure the step inside (kind "solve", "weights", "rest", ...)."""
        t = self.clock()
        try:
            yield
        finally:
            self.steps.setdefault(kind, []).append(float(self.clock() - t))

    def step_s(self, kind: str) -> float:
        """The expected duration of the next step `kind`: the slower of its last two runs,
        or (never run) the longest step measured so far."""
        runs = self.steps.get(kind)
        if runs:
            return max(runs[-2:])
        if kind == "val":  # the validation frames' bone solves: the fit frames' rate
            per = self.step_s("solve") / self.fit_frames + self.read_per_frame
            return self.val_frames * per
        return max((max(r) for r in self.steps.values() if r), default=0.0)

    def pca_estimate(self) -> float:
        """Seconds of the bone PCA: every training and validation frame's bones, then the
        PCA."""
        solve = self.step_s("solve") / self.fit_frames
        frames = self.train_frames + self.val_frames
        scale = max(1.0, frames / self.fit_frames)
        return frames * (solve + self.read_per_frame) + self.pca_s * scale

    def post_estimate(self) -> float:
        """Seconds of the round-trip errors, encoding every frame and writing."""
        rt = self.train_frames + self.val_frames
        per = self.read_per_frame + self.encode_per_frame
        return (self.projection_s + rt * (per + self.decode_per_frame)
                + self.all_frames * per)

    def finish_estimate(self) -> float:
        """Seconds of all the finishing work after the last sweep, `SAFETY` included."""
        quantise = self.step_s("solve") + self.step_s("rest")
        return SAFETY * (quantise + self.pca_estimate() + self.post_estimate())

    def may_start(self, *kinds: str) -> bool:
        """Whether the steps `kinds` started now, and the finishing work after them, would
        end by the deadline."""
        if self.deadline is None:
            return True
        steps = sum(self.step_s(k) for k in kinds)
        return self.clock() + steps + self.finish_estimate() <= self.deadline

    def post_deadline(self) -> float | None:
        """The deadline of the max-error scan and the corrective: the fit's deadline less
        the errors' and encoding's estimate (None: no deadline)."""
        if self.deadline is None:
            return None
        return self.deadline - SAFETY * self.post_estimate()


@contextmanager
def deadline_threads(deadline: float | None) -> Iterator[None]:
    """BLAS on one thread inside, where a `deadline` is set (None: unchanged). The fit's
    BLAS work is small matrix products and a (12K, 12K) eigendecomposition; on a loaded
    machine BLAS's own threads made the finishing work after the last sweep 2-20x slower
    (one full-resolution Gram product: 2.5 s on two threads at load 13, 0.04 s on one),
    which is the work a deadline cannot cut (benchmarks/demo_budget.py)."""
    if deadline is None:
        yield
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1, "blas"):
        yield
