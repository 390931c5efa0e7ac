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
#: a round adds at most one bone per this many bones so far
_GROW_SHARE = 4
#: rounds of bone insertion (each `_GROW_SWEEPS` sweeps)
_GROW_ROUNDS = 8
#: sweeps (weight update, rest pose) after an insertion before the round is judged: on samba
#: (all frames) one sweep left the worst vertex above where it started (1.14 -> 1.28 %), a
#: second brought it to 0.93 %, as the new bone's neighbours settle
_GROW_SWEEPS = 2
#: rounds in a row that may leave the worst vertex above the best so far before growth
#: stops: a round's least-squares sweeps can push another vertex up, and a later round,
#: seeded there, brings it down. samba: 0.93 -> 1.06 -> 0.81 %; chickenCrossing (all
#: frames given): 1.53 -> 2.25 -> 1.64 -> then down to 0.86 % at +27 bones, where stopping
#: after two such rounds kept 1.53 % (1.52 % with the latent, d = 128)
_PATIENCE = 3
#: vertices a new bone starts from (its seed's rest-pose neighbours): measured on samba[:48]
#: and chickenCrossing, 16 lowered the worst vertex each round where ~N/2K (150) did not
_SEED_VERTICES = 16


def grow_bones(skin: Skin, frames: np.ndarray, data: FitFrames, opts: dict[str, Any],
                reserve: FinishReserve, progress: ProgressFn | None
                ) -> tuple[Skin, FitInfo]:
    """Bones added where the worst vertices are (SSDR's iterative bone insertion, Le & Deng
    2012, driven by the largest vertex error instead of the total): while the skin's
    largest vertex error over the fit frames `(F, N, 3)` (training and validation frames)
    with free per-frame bones is above `_SKIN_MARGIN` x the max-error limit, a new bone at
    each of the worst regions of the last round's skin (a quarter of its bones a round, at
    most `grow` in all; each takes the `_SEED_VERTICES` around its worst vertex), then
    `_GROW_SWEEPS` weight updates and rest poses. Each round builds on the last one, and
    the skin kept is the one with the lowest worst vertex (the start included): growth
    stops after `_PATIENCE` rounds in a row that do not lower it, or `_GROW_ROUNDS`.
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
    start, cut, misses = skin.num_bones, False, 0
    best, best_err = skin, float(err.max())
    for _ in range(_GROW_ROUNDS):
        room = min(opts["grow"] - (skin.num_bones - start), 65535 - skin.num_bones,
                   N - skin.num_bones)
        if best_err <= above or room <= 0:
            break
        if not reserve.may_start("solve", *("weights", "solve", "rest", "solve") * _GROW_SWEEPS,
                                 "solve"):
            cut = True
            break
        count = min(room, max(1, skin.num_bones // _GROW_SHARE))
        clusters = bone_seeds(skin.rest, err, count, above, min(_SEED_VERTICES, N))
        if not clusters:  # the last round's skin is below the margin everywhere
            break
        skin = insert_bones(skin, clusters)
        with reserve.timed("solve"):
            X = solve_bones(skin, frames)
        for _ in range(_GROW_SWEEPS):
            with reserve.timed("weights"):
                skin = update_weights(skin, frames, X, opts["candidates"])
            with reserve.timed("solve"):
                X = solve_bones(skin, frames)
            with reserve.timed("rest"):
                skin = Skin(update_rest(skin, frames, X), skin.index, skin.weight,
                            skin.num_bones)
            with reserve.timed("solve"):
                X = solve_bones(skin, frames)
        err = vertex_max_errors(skin.matrix(), frames, X)
        if float(err.max()) >= best_err:
            misses += 1
            if misses >= _PATIENCE:
                break
            continue
        best, best_err, misses = skin, float(err.max()), 0
        if progress is not None:
            progress({"bones": best.num_bones, "bones_added": best.num_bones - start,
                      "skin_max_error": best_err / diagonal})
    info: FitInfo = {"bones_start": start, "bones_added": best.num_bones - start,
                     "skin_max_error": best_err / diagonal}
    if cut:
        info["bones_cut"] = True
    return best, info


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
