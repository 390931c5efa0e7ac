"""The default codec's max-error target (`--opt max_error`): the latent size that brings the
worst vertex of the training and validation frames under the limit within the `min_ratio`
budget, the deadline's cut of that scan, the messages that say which target was kept, and
the opt-in sparse corrective for the vertex-frames still above it."""

from __future__ import annotations

import math
import time
from typing import Any, TypeVar

import numpy as np

from dynsurf.codec.base import (
    FitInfo,
)
from dynsurf.codec.corrective import build_corrective, corrective_bytes
from dynsurf.codec.skin.latent_skin import LatentSkin
from dynsurf.codec.skin.passes import FitFrames

S = TypeVar("S", bound=LatentSkin)

#: the corrective stores the residuals above this fraction of the max-error limit (a margin
#: for the float rounding between the fit's encoding and a later one)
_TAU = 0.95


def past(deadline: float | None, ahead: float = 0.0) -> bool:
    """Whether `deadline` (a `time.monotonic()` value; None: none) has passed, or will have
    after `ahead` more seconds (the step about to start)."""
    return deadline is not None and time.monotonic() + ahead >= deadline


def max_error_dim(codec: LatentSkin, data: FitFrames, d_rms: int, opts: dict[str, Any],
                   deadline: float | None = None) -> tuple[int, bool, FitInfo]:
    """Latent size for the worst-case target, and whether the sparse corrective
    (`dynsurf_corrective.py`) closes the rest: `(d, corrective, record for fit_info)`.

    The error target holds; the ratio floor is a preference. The smallest d >= `d_rms` whose
    largest vertex error over the training and validation frames is <= `max_error` x
    diagonal, when it fits the `min_ratio` byte budget (raw float32 / (decoder + float32
    latents) over those frames). Otherwise, of that d (beyond the budget) and each scanned d
    with a corrective for the vertex-frames still above the limit (`_TAU` of it): the largest
    d inside the budget (the budget spent on the latent, which also serves frames the fit
    never saw), or when none fits, the fewest bytes. Without the corrective (`--opt
    corrective=0`) and no d meeting the target: the largest d (`--latent`, the frame count
    and 12K bound it).

    With a `deadline` the scan runs in a few steps, smallest sizes first, and stops once it
    has passed (`max_error_cut` in the record): the smallest passing size checked, else the
    largest checked (`d_rms` when none was), no corrective. The errors of each size do not
    depend on the steps, so a scan the deadline does not cut chooses as without one."""
    max_error, min_ratio, chunk = opts["max_error"], opts["min_ratio"], opts["chunk"]
    F, N, _ = data.shape
    T = F + data.val_frames  # the frames whose latents a model stores
    d_max = codec.latent_dim
    fixed = codec.nbytes() - d_max * codec._basis_stored[0].nbytes
    per_d = codec._basis_stored[0].nbytes + 4 * T
    raw = T * N * 12

    def bytes_at(d: int) -> int:
        return fixed + d * per_d

    d_budget = d_max
    if min_ratio > 0:
        affordable = int((raw / min_ratio - fixed) // per_d)
        d_budget = max(d_rms, min(d_max, affordable))
    lo, hi = data.bounds()
    diagonal = max(float(np.linalg.norm(hi.astype(np.float64) - lo)), 1e-30)
    limit = max_error * diagonal
    tau = _TAU * limit
    dims = np.arange(d_rms, d_max + 1)
    # coarse-to-fine scan: errors at a few sizes, then every size in the first passing bracket
    coarse = np.unique(np.r_[dims[:: max(1, len(dims) // 8)], d_budget, d_max])
    per_size = 0.0  # measured seconds of the scan per latent size (the first step's)
    if deadline is None:
        stats = data.worst_errors(codec, coarse, chunk, tau)
    else:
        # the first step checks one size, which times a step: a later step starts only
        # when, at that rate per size (an upper bound: sizes share a pass), it ends in time
        parts: list[np.ndarray] = []
        steps = [coarse[:1], *np.array_split(coarse[1:], min(len(coarse) - 1, 2))]
        for step in (s for s in steps if len(s)):
            if past(deadline, per_size * len(step)):
                break
            t = time.monotonic()
            parts.append(data.worst_errors(codec, step, chunk, tau))
            per_size = max(per_size, (time.monotonic() - t) / len(step))
        stats = np.concatenate(parts, axis=1) if parts else np.zeros((3, 0))
        if stats.shape[1] < len(coarse):
            return cut_dim(coarse[: stats.shape[1]], stats, d_rms, d_budget, limit,
                            diagonal, raw, bytes_at)
    worst = dict(zip(coarse.tolist(), stats[0].tolist(), strict=True))
    over = {d: (int(stats[1, i]), int(stats[2, i])) for i, d in enumerate(coarse.tolist())}
    passing = [d for d in coarse.tolist() if worst[d] <= limit]
    d_pure = passing[0] if passing else None
    cut = False
    if passing:
        below = [c for c in coarse.tolist() if c < passing[0]]
        fine = np.arange(below[-1] + 1 if below else d_rms, passing[0])
        if len(fine) and past(deadline, per_size * len(fine)):  # no time for a fine scan:
            # the first passing coarse size
            cut = True
        elif len(fine):
            worst.update(zip(fine.tolist(), data.worst_errors(codec, fine, chunk, tau)[0]
                             .tolist(), strict=True))
            ok = [f for f in fine.tolist() if worst[f] <= limit]
            d_pure = ok[0] if ok else d_pure
    # (bytes, d, corrective) of every way to meet the target; the pure latent first on ties
    options: list[tuple[int, int, bool]] = []
    if d_pure is not None:
        options.append((bytes_at(d_pure), d_pure, False))
    if opts["corrective"] and (d_pure is None or d_pure > d_budget) and past(
            deadline, 7 * per_size):
        cut = True  # no time for the residual pass: the latent alone
    elif opts["corrective"] and (d_pure is None or d_pure > d_budget):
        # the sizes just inside the budget too: there a small corrective may keep both
        near = np.setdiff1d(np.arange(max(d_rms, d_budget - 6), d_budget + 1), coarse)
        if len(near):
            more = data.worst_errors(codec, near, chunk, tau)
            for i, d in enumerate(near.tolist()):
                worst[d], over[d] = float(more[0, i]), (int(more[1, i]), int(more[2, i]))
        options += [(bytes_at(d) + corrective_bytes(e, f, d, N), d, True)
                    for d, (e, f) in over.items() if worst[d] > limit]
    # within the ratio floor: the largest latent (lowest mean error, and the best on frames
    # the fit never saw, which the corrective cannot help); else the fewest bytes
    within = [o for o in options if min_ratio <= 0 or o[0] <= raw / min_ratio]
    if within:
        total, d, corr = max(within, key=lambda o: (o[1], -o[0], not o[2]))
    elif options:
        total, d, corr = min(options, key=lambda o: (o[0], o[2], o[1]))
    else:  # the target is out of reach: the most the latent can do
        d, corr = d_max, False
        total = bytes_at(d)
    info: FitInfo = {
        "latent_dim_rms": int(d_rms), "latent_dim_budget": int(d_budget),
        "max_error_fit": worst[d] / diagonal, "max_error_met": bool(worst[d] <= limit),
        "ratio_fit": raw / total, "corrective": bool(opts["corrective"]),
    }
    if cut:
        info["max_error_cut"] = True
    return int(d), corr, info


def cut_dim(checked: np.ndarray, stats: np.ndarray, d_rms: int, d_budget: int, limit: float,
             diagonal: float, raw: int, bytes_at: Any) -> tuple[int, bool, FitInfo]:
    """`max_error_dim`'s choice when the deadline cut its scan after the sizes `checked
    (k,)` with `stats (3, k)`: the smallest checked size that meets the limit, else the
    largest checked, else (none checked) `d_rms`; never a corrective."""
    info: FitInfo = {"latent_dim_rms": int(d_rms), "latent_dim_budget": int(d_budget),
                     "max_error_cut": True}
    if not len(checked):
        return int(d_rms), False, info
    ok = np.nonzero(stats[0] <= limit)[0]
    i = int(ok[0]) if len(ok) else len(checked) - 1
    d = int(checked[i])
    info["max_error_fit"] = float(stats[0, i]) / diagonal
    info["max_error_met"] = bool(stats[0, i] <= limit)
    info["ratio_fit"] = raw / bytes_at(d)
    info["corrective"] = False
    return d, False, info


def kept_message(info: FitInfo) -> str:
    """The one line a fit prints when it could not meet both the max-error target and the
    ratio floor: which one it kept, with both figures."""
    err = f"max error {100 * info['max_error_fit']:.3f} % of the diagonal"
    ratio = f"ratio {info['ratio_fit']:.1f}:1"
    target = f"max_error {100 * info['max_error']:g} %"
    floor = f"min_ratio {info['min_ratio']:g}"
    if info["kept"] == "max_error":
        return f"dynsurf: kept {target} ({err}) at {ratio}, below {floor}"
    if info["kept"] == "min_ratio":
        return f"dynsurf: kept {floor} ({ratio}); {err}, above {target}"
    return f"dynsurf: met neither {target} ({err}) nor {floor} ({ratio})"


def cut_message(info: FitInfo, d: int) -> str:
    """The one line a fit prints when its deadline cut the max-error scan."""
    if "max_error_fit" not in info:
        return (f"dynsurf: the time budget cut the max-error check (target "
                f"{100 * info['max_error']:g} % of the diagonal): latent {d} from the RMS "
                "target, its max error unchecked")
    return (f"dynsurf: the time budget cut the max-error scan at latent {d}: max error "
            f"{100 * info['max_error_fit']:.3f} % of the diagonal (target "
            f"{100 * info['max_error']:g} %)")


def close_with_corrective(codec: S, data: FitFrames, info: FitInfo,
                           opts: dict[str, Any]) -> S:
    """`codec` with the corrective of the training and validation frames' residuals above
    `_TAU` x the limit (none needed: `codec` itself); the record updated with what it
    reaches and costs."""
    lo, hi = data.bounds()
    diagonal = max(float(np.linalg.norm(hi.astype(np.float64) - lo)), 1e-30)
    tau = _TAU * opts["max_error"] * diagonal
    latents, entries, kept = data.residuals(codec, tau, opts["chunk"])
    corr = build_corrective(latents, entries)
    if corr is None:
        info["max_error_fit"] = kept / diagonal
        info["max_error_met"] = bool(kept <= opts["max_error"] * diagonal)
        return codec
    out = type(codec)(codec._stored, codec.num_bones, codec._x0, codec._basis_stored, corr)
    # what is left: the errors at or below tau, and the int16 rounding of the residuals
    left = max(kept, corr.step * math.sqrt(3) / 2)
    info["max_error_fit"] = left / diagonal
    info["max_error_met"] = bool(left <= opts["max_error"] * diagonal)
    return out
