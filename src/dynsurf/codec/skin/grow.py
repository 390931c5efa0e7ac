"""Bones added where the default codec's skin leaves its worst vertices (SSDR's iterative
bone insertion, Le & Deng 2012, driven by the largest vertex error), within the fit's
deadline reserve."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from dynsurf.codec.base import (
    FitInfo,
    ProgressFn,
)
from dynsurf.codec.skin.decompose import (
    Skin,
    bone_seeds,
    insert_bones,
    solve_bones,
    update_rest,
    update_weights,
    vertex_max_errors,
)
from dynsurf.codec.skin.passes import FitFrames
from dynsurf.codec.skin.reserve import FinishReserve

#: bones are added while the skin's worst vertex (free per-frame bones, fit frames) is above
#: this fraction of the max-error limit: the latent adds its truncation on top
_SKIN_MARGIN = 0.8
#: rounds of bone insertion (each `_GROW_SWEEPS` sweeps)
_GROW_ROUNDS = 6
#: sweeps (weight update, rest pose) after an insertion before the round is judged: on samba
#: (all frames) one sweep left the worst vertex above where it started (1.14 -> 1.28 %), a
#: second brought it to 0.93 %, as the new bone's neighbours settle
_GROW_SWEEPS = 2
#: vertices a new bone starts from (its seed's rest-pose neighbours): measured on samba[:48]
#: and chickenCrossing, 16 lowered the worst vertex each round where ~N/2K (150) did not
_SEED_VERTICES = 16


def grow_bones(skin: Skin, frames: np.ndarray, data: FitFrames, opts: dict[str, Any],
                reserve: FinishReserve, progress: ProgressFn | None
                ) -> tuple[Skin, FitInfo]:
    """Bones added where the worst vertices are (SSDR's iterative bone insertion, Le & Deng
    2012, driven by the largest vertex error instead of the total): while the skin's
    largest vertex error over the fit frames `(F, N, 3)` with free per-frame bones is above
    `_SKIN_MARGIN` x the max-error limit, a new bone at each of the worst regions (a
    quarter of the bones so far a round, at most `grow` in all; each takes the
    `_SEED_VERTICES` around its worst vertex), then `_GROW_SWEEPS` weight updates and
    rest poses; a round that does not lower the worst vertex is dropped, and the rounds
    after it add one bone each (at the worst vertex) until one of those does not pay.
    A round starts only when it and the finishing work after it end by the fit's deadline
    (`reserve`; its solves are timed as the sweeps' are); a round the deadline leaves out is
    recorded as `bones_cut`. Returns the skin and the record (`bones_added`,
    `skin_max_error` as a fraction of the diagonal)."""
    lo, hi = data.bounds()
    diagonal = max(float(np.linalg.norm(hi.astype(np.float64) - lo)), 1e-30)
    above = _SKIN_MARGIN * opts["max_error"] * diagonal
    N = skin.rest.shape[0]
    X = solve_bones(skin, frames)
    err = vertex_max_errors(skin.matrix(), frames, X)
    start, added, single, cut = skin.num_bones, 0, False, False
    for _ in range(_GROW_ROUNDS):
        room = min(opts["grow"] - added, 65535 - skin.num_bones, N - skin.num_bones)
        if err.max() <= above or room <= 0:
            break
        if not reserve.may_start("solve", *("weights", "solve", "rest", "solve") * _GROW_SWEEPS,
                                 "solve"):
            cut = True
            break
        count = 1 if single else min(room, max(1, skin.num_bones // 4))
        clusters = bone_seeds(skin.rest, err, count, above, min(_SEED_VERTICES, N))
        cand = insert_bones(skin, clusters)
        with reserve.timed("solve"):
            Xc = solve_bones(cand, frames)
        for _ in range(_GROW_SWEEPS):
            with reserve.timed("weights"):
                cand = update_weights(cand, frames, Xc, opts["candidates"])
            with reserve.timed("solve"):
                Xc = solve_bones(cand, frames)
            with reserve.timed("rest"):
                cand = Skin(update_rest(cand, frames, Xc), cand.index, cand.weight,
                            cand.num_bones)
            with reserve.timed("solve"):
                Xc = solve_bones(cand, frames)
        err_c = vertex_max_errors(cand.matrix(), frames, Xc)
        if err_c.max() >= err.max():
            if single or len(clusters) == 1:
                break
            single = True  # a round of several that did not pay: one bone at the worst vertex
            continue
        skin, X, err, added = cand, Xc, err_c, added + len(clusters)
        if progress is not None:
            progress({"bones": skin.num_bones, "bones_added": added,
                      "skin_max_error": float(err.max()) / diagonal})
    info: FitInfo = {"bones_start": start, "bones_added": added,
                     "skin_max_error": float(err.max()) / diagonal}
    if cut:
        info["bones_cut"] = True
    return skin, info


def bones_progress(progress: ProgressFn | None, done: int, sweeps: int, t0: float,
                    elapsed0: float) -> ProgressFn | None:
    """The fit's progress callback for the bone-insertion rounds: records of `stage: bones`
    (each costs about one sweep) at the last sweep's epoch."""
    if progress is None:
        return None

    def report(rec: dict[str, Any]) -> None:
        progress({"epoch": done, "epochs": sweeps, "stage": "bones",
                  "elapsed_s": elapsed0 + time.monotonic() - t0, "train_error": None,
                  "val_error": None, **rec})

    return report
