"""`dynsurf eval`: how well a model reproduces a dataset, and how small it is.

Figures per motion and split (`all`, `train`, `validation`, `holdout`), schema
"dynsurf.eval" version 1 (documented in docs/codecs.md):

- vertex error: mean and max Euclidean distance between reconstructed and captured
  vertices, in data units and in percent of the motion's diagonal = the bounding-box
  diagonal of that motion's captured vertices (root re-applied) over all its frames;
- `hausdorff`: the paper's one-sided Hausdorff distance, reconstructed vertices to the
  captured surface (exact point-to-surface), on up to `hausdorff_frames` frames per split
  spread evenly over it (`all` uses the union of those frames);
- `kg`: Karni & Gotsman error over the split's frames;
- sizes and compression ratios (see `size_figures`);
- interpolation: the decoded latent midpoint of frames t and t+2 against frame t+1, and the
  codec's blend (`Codec.decode_mix`, see `blend_figures`): `far_edge_deviation_pct` (edge
  lengths along the blends between the most distant latent pairs) and `gaps.<k>` (the
  half-way blend of frames t and t+k against the captured t+k/2, next to the vertex lerp of
  the two captured frames) for k = 4, 8, 16, pooled over sequences.

Reconstructions decode the latents *stored in the model* (what a player would show);
dataset motions the model has no latents for are encoded on the fly and count as
`holdout`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, TypedDict

import numpy as np

from dynsurf import metrics
from dynsurf.codec.base import decode_chunked
from dynsurf.data.dataset import Dataset
from dynsurf.model.store import Model

EVAL_SCHEMA = "dynsurf.eval"
EVAL_VERSION = 1
SPLITS = ("all", "train", "validation", "holdout")
BLOCK = 128


def decode_blocks(model: Model, z: np.ndarray) -> np.ndarray:
    """Latents `(T, d)` -> centred frames `(T, N, 3)` float32, `BLOCK` frames at a time."""
    return decode_chunked(model.codec, z, BLOCK)


def motion_latents(model: Model, name: str, vertices: np.ndarray) -> tuple[np.ndarray, str]:
    """The stored latents of a motion, or fresh encodings when the model lacks them.
    `vertices (T, N, 3)` -> (latents `(T, d)` float32, "stored"|"encoded")."""
    z = model.latents.get(name)
    if z is not None and len(z) == len(vertices):
        return z, "stored"
    from dynsurf.model.train import encode_motion

    return encode_motion(model.codec, vertices), "encoded"


def split_indices(model: Model, name: str, frames: int, source: str) -> dict[str, np.ndarray]:
    """Frame indices `(n,)` int64 of each split (`all`, `train`, `validation`, `holdout`) of
    motion `name` with `frames` frames."""
    split = model.split
    idx_all = np.arange(frames)
    if source == "encoded" or name in split.get("holdout", []):
        empty = np.zeros(0, np.int64)
        return {"all": idx_all, "train": empty, "validation": empty, "holdout": idx_all}
    val = np.asarray(split.get("validation", {}).get(name, []), np.int64)
    val = val[val < frames]
    mask = np.ones(frames, bool)
    mask[val] = False
    return {"all": idx_all, "train": np.nonzero(mask)[0], "validation": np.sort(val),
            "holdout": np.zeros(0, np.int64)}


def spread(idx: np.ndarray, count: int) -> np.ndarray:
    """Up to `count` indices spread evenly over `idx` (all of them when there are fewer).
    `idx (n,)` -> `(min(n, count),)`."""
    if len(idx) <= count:
        return idx
    return idx[np.linspace(0, len(idx) - 1, count).round().astype(np.int64)]


class SplitFigures(TypedDict):
    """One split's error figures (the eval report's `sequences.<motion>.<split>` and
    `overall.<split>`): data units and % of the bounding-box diagonal."""

    frames: int
    mean_error: float
    max_error: float
    kg: float
    hausdorff: float | None
    hausdorff_max: float | None
    hausdorff_frames: int
    mean_error_pct_diag: float
    max_error_pct_diag: float
    hausdorff_pct_diag: float | None
    hausdorff_max_pct_diag: float | None


@dataclass(frozen=True)
class _Sums:
    """What pooling a split over motions needs beside its figures: the KG sums and the
    Hausdorff distances of the frames measured."""

    kg_num: float
    kg_den: float
    hausdorff: list[float]


def _split_figures(per_frame: dict[str, np.ndarray], hd: dict[int, float], idx: np.ndarray,
                   diag: float) -> tuple[SplitFigures, _Sums]:
    kg_num = float(per_frame["kg_num"][idx].sum())
    kg_den = float(per_frame["kg_den"][idx].sum())
    h = np.array([hd[int(i)] for i in idx if int(i) in hd])
    mean_e = float(per_frame["mean"][idx].mean())
    max_e = float(per_frame["max"][idx].max())
    hd_mean = float(h.mean()) if len(h) else None
    hd_max = float(h.max()) if len(h) else None
    fig: SplitFigures = {
        "frames": int(len(idx)),
        "mean_error": mean_e,
        "max_error": max_e,
        "kg": metrics.kg_from_sums(kg_num, kg_den),
        "hausdorff": hd_mean,
        "hausdorff_max": hd_max,
        "hausdorff_frames": int(len(h)),
        "mean_error_pct_diag": metrics.pct(mean_e, diag),
        "max_error_pct_diag": metrics.pct(max_e, diag),
        "hausdorff_pct_diag": None if hd_mean is None else metrics.pct(hd_mean, diag),
        "hausdorff_max_pct_diag": None if hd_max is None else metrics.pct(hd_max, diag),
    }
    return fig, _Sums(kg_num, kg_den, h.tolist())


def frame_figures(
    model: Model, seq: Any, z: np.ndarray, faces: np.ndarray, hausdorff_at: np.ndarray
) -> tuple[dict[str, np.ndarray], dict[int, float], float]:
    """Per-frame error figures of one motion, decoded in bounded blocks: mean and max
    vertex error, the two KG sums, Hausdorff at the frames `hausdorff_at`, and the diagonal.
    Vertices `(T, N, 3)`."""
    T = len(seq)
    per = {k: np.zeros(T) for k in ("mean", "max", "kg_num", "kg_den")}
    want = set(int(t) for t in hausdorff_at)
    hd: dict[int, float] = {}
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for a in range(0, T, BLOCK):
        orig = np.asarray(seq.vertices[a : a + BLOCK], np.float32)
        recon = np.asarray(model.codec.decode(z[a : a + BLOCK]), np.float32)
        err = metrics.vertex_errors(orig, recon)
        sl = slice(a, a + len(orig))
        per["mean"][sl], per["max"][sl] = err.mean(axis=1), err.max(axis=1)
        per["kg_num"][sl], per["kg_den"][sl] = metrics.kg_frame_sums(orig, recon)
        cap_lo = orig.min(axis=1) + seq.root[sl]
        cap_hi = orig.max(axis=1) + seq.root[sl]
        lo, hi = np.minimum(lo, cap_lo.min(axis=0)), np.maximum(hi, cap_hi.max(axis=0))
        for t in sorted(w for w in want if a <= w < a + len(orig)):
            hd[t] = metrics.hausdorff_one_sided(recon[t - a], orig[t - a], faces)
    return per, hd, float(np.linalg.norm(hi.astype(np.float64) - lo))


def _pooled(parts: list[tuple[SplitFigures, _Sums, float]]) -> SplitFigures | None:
    """Frame-weighted aggregate of one split over several motions (diag per motion)."""
    parts = [(p, s, d) for p, s, d in parts if p["frames"] > 0]
    if not parts:
        return None
    n = sum(p["frames"] for p, _, _ in parts)
    hs = [(h, d) for _, s, d in parts for h in s.hausdorff]
    num, den = sum(s.kg_num for _, s, _ in parts), sum(s.kg_den for _, s, _ in parts)
    return {
        "frames": n,
        "mean_error": sum(p["mean_error"] * p["frames"] for p, _, _ in parts) / n,
        "mean_error_pct_diag": sum(p["mean_error_pct_diag"] * p["frames"]
                                   for p, _, _ in parts) / n,
        "max_error": max(p["max_error"] for p, _, _ in parts),
        "max_error_pct_diag": max(p["max_error_pct_diag"] for p, _, _ in parts),
        "kg": metrics.kg_from_sums(num, den),
        "hausdorff": float(np.mean([h for h, _ in hs])) if hs else None,
        "hausdorff_pct_diag": float(np.mean([metrics.pct(h, d) for h, d in hs])) if hs else None,
        "hausdorff_max": float(max(h for h, _ in hs)) if hs else None,
        "hausdorff_max_pct_diag": float(max(metrics.pct(h, d) for h, d in hs)) if hs else None,
        "hausdorff_frames": len(hs),
    }


class SizeFigures(TypedDict):
    """The eval report's `sizes` (bytes, ratios, bits per vertex and frame)."""

    frames: int
    raw_float32_bytes: int
    obj_bytes: int
    decoder_bytes: int
    latent_bytes: int
    root_bytes: int
    faces_bytes: int
    total_bytes: int
    ratio_raw: float
    ratio_obj: float
    bpvf: float
    latent_bytes_per_frame: int


def size_figures(model: Model, dataset: Dataset, names: list[str]) -> SizeFigures:
    """Sizes in bytes. `total_bytes` = decoder (as stored) + latents (float32, as stored) +
    root trajectories: everything needed to replay the captured surfaces except the faces,
    which raw float32 vertex data does not contain either. `ratio_raw` = raw float32 vertices
    / total; `ratio_obj` = OBJ text (one 'v %f %f %f' / 'f a b c' file per frame, counted
    exactly) / (total + faces); `bpvf` = total bits / (frames x vertices), the literature's rate
    (faces apart; raw float32 is 96)."""
    frames = sum(dataset.motion_meta(n).frames for n in names)
    lat = sum(int(model.latents[n].nbytes) if n in model.latents else
              dataset.motion_meta(n).frames * model.latent_dim * 4 for n in names)
    roots = frames * 3 * 4
    obj = 0
    for n in names:
        seq = dataset.motion(n)
        for a in range(0, len(seq), 64):
            cap = np.asarray(seq.vertices[a : a + 64], np.float64) + seq.root[a : a + 64, None]
            obj += metrics.obj_text_bytes(cap, dataset.faces) - len(cap) * metrics.obj_face_bytes(
                dataset.faces)
    obj += frames * metrics.obj_face_bytes(dataset.faces)
    raw = metrics.raw_float32_bytes(frames, dataset.num_vertices)
    dec = int(model.codec.nbytes())
    total = dec + lat + roots
    faces_b = int(np.asarray(dataset.faces, np.int32).nbytes)
    return {
        "frames": frames,
        "raw_float32_bytes": raw,
        "obj_bytes": obj,
        "decoder_bytes": dec,
        "latent_bytes": lat,
        "root_bytes": roots,
        "faces_bytes": faces_b,
        "total_bytes": total,
        "ratio_raw": metrics.ratio(raw, total),
        "ratio_obj": metrics.ratio(obj, total + faces_b),
        "bpvf": metrics.bits_per_vertex_frame(total, frames, dataset.num_vertices),
        "latent_bytes_per_frame": model.latent_dim * 4,
    }


def _interpolation(
    model: Model, seq: Any, z: np.ndarray, pairs: int, diag: float
) -> dict[str, Any] | None:
    T = len(z)
    if T < 3:
        return None
    t = spread(np.arange(T - 2), pairs)
    mid = decode_blocks(model, 0.5 * (z[t] + z[t + 2]))
    own = decode_blocks(model, z[t + 1])
    truth = np.asarray(seq.vertices[t + 1], np.float32)
    lerp = 0.5 * (np.asarray(seq.vertices[t], np.float64) + seq.vertices[t + 2])
    e_mid = float(metrics.vertex_errors(truth, mid).mean())
    return {
        "pairs": int(len(t)),
        "mean_error": e_mid,
        "mean_error_pct_diag": metrics.pct(e_mid, diag),
        "reconstruction_mean_error": float(metrics.vertex_errors(truth, own).mean()),
        "vertex_lerp_mean_error": float(metrics.vertex_errors(truth, lerp).mean()),
    }


#: frame gaps k of the blend measure (midpoint of t and t+k against the captured t+k/2)
BLEND_GAPS = (4, 8, 16)
#: most distant latent pairs whose blend paths `far_edge_deviation` follows, and path samples
FAR_PAIRS = 3
FAR_STEPS = 9

#: mix(latents (T, M, d), weights (T, M)) -> frames (T, N, 3): a codec's blend operator
MixFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def mesh_edges(faces: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Unique edges `(E, 2)` of triangles `faces` `(F, 3)`, without those of zero length in
    some frame of `vertices` `(T, N, 3)` (degenerate, no relative length)."""
    f = np.asarray(faces, np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    e = e[e[:, 0] != e[:, 1]]
    shortest = np.min([edge_lengths(vertices[a : a + BLOCK], e).min(axis=0)
                       for a in range(0, len(vertices), BLOCK)], axis=0)
    return e[shortest > 1e-6 * np.median(shortest)]


def edge_lengths(vertices: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Lengths `(..., E)` of `edges` `(E, 2)` in frames `(..., N, 3)`."""
    v = np.asarray(vertices, np.float64)
    return np.linalg.norm(v[..., edges[:, 0], :] - v[..., edges[:, 1], :], axis=-1)


#: bytes of squared distances `far_latent_pairs` holds at a time
FAR_BLOCK_BYTES = 1 << 22


def far_latent_pairs(z: np.ndarray, count: int = FAR_PAIRS) -> list[tuple[int, int]]:
    """`count` frame pairs of latents `(T, d)` farthest apart, greedily (each frame used once):
    per round the pair (a, b) of largest squared distance among unused frames, the first in
    row-major order on ties. The `(T, T)` distances are computed a block of rows at a time
    (`FAR_BLOCK_BYTES`), never held whole: a long motion's matrix would not fit in memory."""
    z = np.asarray(z, np.float64)
    T = len(z)
    sq = (z * z).sum(axis=1)
    rows = max(1, FAR_BLOCK_BYTES // (8 * max(T, 1)))
    used = np.zeros(T, bool)
    out: list[tuple[int, int]] = []
    for _ in range(min(count, T // 2)):
        best, pair = -np.inf, (0, 0)
        for r0 in range(0, T, rows):
            r1 = min(T, r0 + rows)
            d = sq[r0:r1, None] + sq[None] - 2.0 * z[r0:r1] @ z.T
            d[used[r0:r1]] = -1.0
            d[:, used] = -1.0
            k = int(np.argmax(d))
            if d.flat[k] > best:
                best, pair = float(d.flat[k]), (r0 + k // T, k % T)
        if best <= 0:
            break
        out.append(pair)
        used[list(pair)] = True
    return out


def far_edge_deviation(mix: MixFn, z: np.ndarray, edges: np.ndarray,
                       pairs: list[tuple[int, int]], steps: int = FAR_STEPS) -> float | None:
    """Mean relative edge-length deviation (fraction) of the worst blend along the paths
    between `pairs` of latents `z` `(T, d)`: at `steps` interior weights w of each pair's
    blend `mix([z_a, z_b], [1-w, w])`, the mean over `edges` of |l / ((1-w) l_a + w l_b) - 1|
    (l_a, l_b: the decoded endpoints' lengths, edges of zero length there left out); the
    largest such mean (docs/codec-dynsurf.md's `edgeFar`). None without pairs."""
    if not pairs:
        return None
    w = np.linspace(0.0, 1.0, steps + 2)
    worst = 0.0
    for a, b in pairs:
        lat = np.repeat(np.asarray(z, np.float32)[[a, b]][None], len(w), axis=0)
        frames = mix(lat, np.stack([1.0 - w, w], axis=1))
        ln = edge_lengths(frames, edges)
        ref = (1.0 - w[:, None]) * ln[0] + w[:, None] * ln[-1]
        ok = (ln[0] > 0) & (ln[-1] > 0)  # an edge the codec collapses has no relative length
        rel = np.abs(ln[1:-1, ok] / ref[1:-1, ok] - 1.0).mean(axis=1)
        worst = max(worst, float(rel.max()))
    return worst


def gap_midpoint_errors(mix: MixFn, vertices: np.ndarray, z: np.ndarray, gap: int,
                        pairs: int) -> tuple[int, float, float]:
    """Blend of frames t and t+gap at weight 1/2 against the captured frame t+gap/2, for up to
    `pairs` t spread over the sequence (`vertices` `(T, N, 3)` centred, latents `(T, d)`):
    (pairs used, mean vertex error of `mix`, mean vertex error of the captured frames' vertex
    lerp), in data units; (0, nan, nan) when the sequence is shorter than gap + 1."""
    T = len(z)
    if gap >= T:
        return 0, float("nan"), float("nan")
    t = spread(np.arange(T - gap), pairs)
    lat = np.stack([z[t], z[t + gap]], axis=1).astype(np.float32)
    truth = np.asarray(vertices[t + gap // 2], np.float32)
    half = np.full((len(t), 2), 0.5)
    got = np.concatenate([mix(lat[a : a + BLOCK], half[a : a + BLOCK])
                          for a in range(0, len(t), BLOCK)])
    lerp = 0.5 * (np.asarray(vertices[t], np.float64) + vertices[t + gap])
    return (int(len(t)), float(metrics.vertex_errors(truth, got).mean()),
            float(metrics.vertex_errors(truth, lerp).mean()))


class GapFigures(TypedDict):
    """The blend measure at one frame gap k (the eval report's `gaps.<k>`)."""

    pairs: int
    mean_error: float
    mean_error_pct_diag: float
    vertex_lerp_mean_error: float
    vertex_lerp_mean_error_pct_diag: float


class BlendFigures(TypedDict):
    """A sequence's (or the pooled) blend measures: far-pair edge deviation, per-gap errors."""

    far_edge_deviation_pct: float | None
    gaps: dict[str, GapFigures]


def blend_figures(mix: MixFn, vertices: np.ndarray, faces: np.ndarray, z: np.ndarray,
                  diag: float, pairs: int = 64) -> BlendFigures:
    """One sequence's blend measures (`vertices` `(T, N, 3)` centred, latents `(T, d)`):
    `far_edge_deviation_pct` and `gaps.<k>` = {pairs, mean_error(_pct_diag),
    vertex_lerp_mean_error(_pct_diag)} for k in `BLEND_GAPS`."""
    v = np.asarray(vertices, np.float32)
    far = far_edge_deviation(mix, z, mesh_edges(faces, v), far_latent_pairs(z))
    gaps: dict[str, GapFigures] = {}
    for k in BLEND_GAPS:
        n, e, el = gap_midpoint_errors(mix, v, z, k, pairs)
        if n == 0:
            continue
        gaps[str(k)] = {"pairs": n, "mean_error": e, "mean_error_pct_diag": metrics.pct(e, diag),
                        "vertex_lerp_mean_error": el,
                        "vertex_lerp_mean_error_pct_diag": metrics.pct(el, diag)}
    return {"far_edge_deviation_pct": None if far is None else 100.0 * far, "gaps": gaps}


_GapError = Literal["mean_error", "mean_error_pct_diag", "vertex_lerp_mean_error",
                    "vertex_lerp_mean_error_pct_diag"]


def _pooled_gap(got: list[GapFigures]) -> GapFigures:
    """One gap's figures over sequences, each weighted by its pairs (some pairs in all)."""
    n = sum(g["pairs"] for g in got)

    def mean(f: _GapError) -> float:
        return sum(g[f] * g["pairs"] for g in got) / n

    return {"pairs": n, "mean_error": mean("mean_error"),
            "mean_error_pct_diag": mean("mean_error_pct_diag"),
            "vertex_lerp_mean_error": mean("vertex_lerp_mean_error"),
            "vertex_lerp_mean_error_pct_diag": mean("vertex_lerp_mean_error_pct_diag")}


def pooled_blend_figures(rows: list[dict[str, Any]]) -> BlendFigures:
    """Blend measures pooled over sequences (`rows`: their interpolation records, each with
    its `blend_figures`): `far_edge_deviation_pct` the mean of the sequences', each gap's
    errors weighted by its pairs."""
    far = [r["far_edge_deviation_pct"] for r in rows if r["far_edge_deviation_pct"] is not None]
    gaps: dict[str, GapFigures] = {}
    for k in map(str, BLEND_GAPS):
        got: list[GapFigures] = [r["gaps"][k] for r in rows if k in r["gaps"]]
        if sum(g["pairs"] for g in got):
            gaps[k] = _pooled_gap(got)
    return {"far_edge_deviation_pct": float(np.mean(far)) if far else None, "gaps": gaps}


def evaluate(
    model: Model,
    dataset: Dataset,
    *,
    hausdorff_frames: int = 8,
    interpolation_pairs: int = 64,
    progress: Any = None,
) -> dict[str, Any]:
    """All figures of `dynsurf eval` as one JSON-ready dict (see module docstring).

    `progress(done, total, name)` is called after each motion when given."""
    model.check_dataset(dataset)
    names = dataset.motion_names
    seqs: dict[str, Any] = {}
    parts: dict[str, list[tuple[SplitFigures, _Sums, float]]] = {s: [] for s in SPLITS}
    interp_rows = []
    for i, name in enumerate(names):
        seq = dataset.motion(name)
        z, source = motion_latents(model, name, seq.vertices)
        idx = split_indices(model, name, len(seq), source)
        picks = {s: spread(idx[s], hausdorff_frames) for s in SPLITS if s != "all"}
        h_frames = np.unique(np.concatenate([*picks.values(), np.zeros(0, np.int64)]))
        if len(h_frames) == 0:
            h_frames = spread(idx["all"], hausdorff_frames)
        per, hd, diag = frame_figures(model, seq, z, dataset.faces, h_frames)
        entry: dict[str, Any] = {"frames": len(seq), "diagonal": diag, "latents": source}
        for s in SPLITS:
            if len(idx[s]) == 0:
                entry[s] = None
                continue
            fig, sums = _split_figures(per, hd, idx[s], diag)
            parts[s].append((fig, sums, diag))
            entry[s] = fig
        it = _interpolation(model, seq, z, interpolation_pairs, diag)
        if it is not None:
            it.update(blend_figures(model.codec.decode_mix, seq.vertices, dataset.faces, z,
                                    diag, interpolation_pairs))
            interp_rows.append(it)
        entry["interpolation"] = it
        seqs[name] = entry
        if progress is not None:
            progress(i + 1, len(names), name)

    overall = {s: _pooled(parts[s]) for s in SPLITS}
    interp = None
    if interp_rows:
        n = sum(r["pairs"] for r in interp_rows)
        interp = {
            "pairs": n,
            **{k: sum(r[k] * r["pairs"] for r in interp_rows) / n
               for k in ("mean_error", "mean_error_pct_diag", "reconstruction_mean_error",
                         "vertex_lerp_mean_error")},
            **pooled_blend_figures(interp_rows),
        }
    return {
        "schema": EVAL_SCHEMA,
        "version": EVAL_VERSION,
        "model": str(model.path),
        "dataset": str(dataset.path),
        "codec": model.codec_name,
        "latent_dim": model.latent_dim,
        "units": dataset.meta.units,
        "diagonal": "per motion: bounding-box diagonal of its captured vertices, all frames",
        "settings": {"hausdorff_frames": hausdorff_frames,
                     "interpolation_pairs": interpolation_pairs},
        "sequences": seqs,
        "overall": overall,
        "sizes": size_figures(model, dataset, names),
        "interpolation": interp,
    }
