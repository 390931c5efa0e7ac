"""Design study and final figures for the dynsurf codec against PCA at equal bytes.

    .venv/bin/python benchmarks/dynsurf_study.py                    # final table, three captures
    .venv/bin/python benchmarks/dynsurf_study.py --study            # + bones x latent grid, PCA
    .venv/bin/python benchmarks/dynsurf_study.py --sample DIR       # + the anny sample dataset
    .venv/bin/python benchmarks/dynsurf_study.py --short 48         # + each capture's first 48
                                                                    #   frames (short captures)
    .venv/bin/python benchmarks/dynsurf_study.py --max-error --short 48   # only the default
                          # fit's worst-vertex table (and the unseen-frames fit), no baselines

Protocol: frames centred on their centroid; 20% of the frames (seeded) held out from the
training frames and passed as validation (the dynsurf fit samples its fit frames from them
too, `fit_includes_validation`: for it they are fitted, not out-of-sample; PCA and Draco
never see them); errors are per-vertex Euclidean distances in % of the bounding-box
diagonal of the centred sequence; compressed bytes = decoder bytes as stored + float32
latents (+ the corrective where the fit stored one); ratio against raw float32 vertices (T x
N x 3 x 4); bpvf = all stored bits / (T x N) (faces counted apart, as in the animated-mesh
compression literature); KG = 100 ||A - A'|| / ||A - E(A)||, E(A) each frame's centroid
(Karni & Gotsman). Each capture is fitted in the same run with `max_error=0` (the
configuration before the max-error target), with the defaults, and with the defaults on
80 % of the frames with only half of the held-out 20 % passed as validation: the other half
("unseen") are frames the fit never saw, which the corrective cannot have memorised. Rows
for PCA at equal bytes, the skin with free per-frame affine bones (an SSDR-like skinning
decomposition: the dynsurf skin with every frame's 12K bone floats stored as float32, no
latent) and, when the DracoPy package is installed, Draco per frame (positions only,
`preserve_order`, the smallest quantisation whose max error is <= 1 %). Decode speed is
measured in the same run as PCA-32 (float32 GEMM), since the machine's cores are shared and
timings drift. Writes benchmarks/results/dynsurf_study.json."""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf import metrics
from dynsurf.codec.base import FitConfig
from dynsurf.codec.skin.codec import DynsurfCodec
from dynsurf.codec.skin.decompose import solve_bones
from dynsurf.data.centre import centre

DATA = Path(os.environ.get("DYNSURF_TEST_DATA")
            or Path(__file__).resolve().parents[2] / "shared" / "data")
RESULTS = Path(__file__).resolve().parent / "results"


def load_capture(name: str) -> tuple[np.ndarray, np.ndarray]:
    with np.load(DATA / f"{name}.npz") as z:
        v, f = z["vertices"].astype(np.float32), z["faces"].astype(np.int64)
    return centre(v)[0].astype(np.float32), f


def split(T: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    idx = np.random.default_rng(seed).permutation(T)
    nv = int(round(0.2 * T))
    return np.sort(idx[nv:]), np.sort(idx[:nv])


def diag(v: np.ndarray) -> float:
    p = v.reshape(-1, 3)
    return float(np.linalg.norm(p.max(0).astype(np.float64) - p.min(0)))


def errs(rec: np.ndarray, ref: np.ndarray, dg: float) -> tuple[float, float]:
    e = np.linalg.norm(rec.astype(np.float64) - ref, axis=-1)
    return 100 * float(e.mean()) / dg, 100 * float(e.max()) / dg


class PCA:
    """PCA baseline with a float16 basis (what the project's PCA codec ships)."""

    #: (training array, mean, vt) of the last SVD: held, so identity cannot be reused
    _svd_cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def __init__(self, train: np.ndarray, k: int):
        cached = PCA._svd_cache
        if cached is None or cached[0] is not train:  # one SVD per training set
            x = train.reshape(len(train), -1).astype(np.float64)
            cached = (train, x.mean(0), np.linalg.svd(x - x.mean(0), full_matrices=False)[2])
            PCA._svd_cache = cached
        _, mean, vt = cached  # k components = the first k rows of the one SVD
        self.mean = mean.astype(np.float32)
        self.basis = vt[:k].astype(np.float16).astype(np.float32)
        self.proj = np.linalg.pinv(self.basis).astype(np.float32)
        self.k = k

    def encode(self, v: np.ndarray) -> np.ndarray:
        return (v.reshape(len(v), -1) - self.mean) @ self.proj

    def decode(self, z: np.ndarray) -> np.ndarray:
        if z.ndim == 1:
            return (z @ self.basis + self.mean).reshape(-1, 3)
        return (z @ self.basis + self.mean).reshape(len(z), -1, 3)

    def nbytes(self) -> int:
        return self.mean.nbytes + self.basis.size * 2


def truncated(codec: DynsurfCodec, d: int) -> DynsurfCodec:
    """The same skin with the first d latent components (PCA components are nested)."""
    return DynsurfCodec(codec._stored, codec.num_bones, codec._x0, codec._basis_stored[:d])


def decode_fps(codec: Any, z: np.ndarray, repeats: int = 7) -> tuple[float, float]:
    """(single-frame decodes per second, batched frames per second): best of `repeats` short
    runs, the usual guard against other jobs on a shared machine."""
    batch = np.ascontiguousarray(np.resize(z, (1024, z.shape[1])), np.float32)
    codec.decode(z[0])
    codec.decode(batch)
    single, batched = 0.0, 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(100):
            codec.decode(z[i % len(z)])
        single = max(single, 100 / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        codec.decode(batch)
        batched = max(batched, len(batch) / (time.perf_counter() - t0))
    return single, batched


def edge_lengths(v: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return np.linalg.norm(v[..., edges[:, 0], :] - v[..., edges[:, 1], :], axis=-1)


def mesh_edges(faces: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unique edges, without degenerate ones (zero length in some frame)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    e = e[e[:, 0] != e[:, 1]]
    shortest = edge_lengths(v, e).min(axis=0)
    return e[shortest > 1e-6 * np.median(shortest)]


def interpolation(codec: Any, v: np.ndarray, z: np.ndarray, faces: np.ndarray,
                  dg: float, pairs: list[tuple[int, int]]) -> dict[str, float]:
    """Midpoint error (decode((z_t + z_t+2)/2) vs real t+1) and edge-length distortion along
    linear latent paths between distant frames (relative to the blend of endpoint lengths)."""
    mid = codec.decode((z[:-2] + z[2:]) / 2)
    mid_err = errs(mid, v[1:-1], dg)[0]
    edges = mesh_edges(faces, v)
    worst_mean, worst_edge, end_dist = 0.0, 0.0, 0.0
    for a, b in pairs:
        la, lb = edge_lengths(codec.decode(z[a]), edges), edge_lengths(codec.decode(z[b]), edges)
        real = edge_lengths(v[[a, b]], edges)
        end_dist = max(end_dist, float(np.abs(np.stack([la, lb]) / real - 1).mean()))
        for t in np.linspace(0, 1, 11)[1:-1]:
            lt = edge_lengths(codec.decode((1 - t) * z[a] + t * z[b]), edges)
            rel = np.abs(lt / ((1 - t) * la + t * lb) - 1)
            worst_mean = max(worst_mean, float(rel.mean()))
            worst_edge = max(worst_edge, float(rel.max()))
    near = []
    for a in range(0, len(z) - 10, max(1, len(z) // 20)):
        la = edge_lengths(codec.decode(z[a]), edges)
        lb = edge_lengths(codec.decode(z[a + 10]), edges)
        lt = edge_lengths(codec.decode((z[a] + z[a + 10]) / 2), edges)
        near.append(float(np.abs(lt / (0.5 * (la + lb)) - 1).mean()))
    return {"midpoint_pct": mid_err, "near_edge_mean_pct": 100 * float(np.mean(near)),
            "path_edge_mean_pct": 100 * worst_mean,
            "path_edge_max_pct": 100 * worst_edge, "endpoint_edge_mean_pct": 100 * end_dist}


def far_pairs(z: np.ndarray, count: int = 3) -> list[tuple[int, int]]:
    """Frame pairs far apart in latent space (different poses / motions)."""
    d = np.linalg.norm(z[:, None] - z[None], axis=-1)
    out = []
    for _ in range(count):
        a, b = np.unravel_index(np.argmax(d), d.shape)
        out.append((int(a), int(b)))
        d[a, :] = d[:, a] = d[b, :] = d[:, b] = -1
    return out


def evaluate(codec: Any, v: np.ndarray, faces: np.ndarray, tr: np.ndarray, va: np.ndarray,
             dg: float, full: bool = True) -> dict[str, Any]:
    z = codec.encode(v).astype(np.float32)
    rec = codec.decode(z)
    T, N, _ = v.shape
    total = codec.nbytes() + T * z.shape[1] * 4
    row: dict[str, Any] = {
        "latent": int(z.shape[1]), "decoder_bytes": int(codec.nbytes()), "bytes": int(total),
        "ratio": T * N * 12 / total, "bpvf": 8 * total / (T * N),
        "kg": metrics.kg_error(v, rec),
    }
    corr = getattr(codec, "corrective", None)
    if corr is not None:
        row["corrective_frames"], row["corrective_entries"] = corr.frames, corr.entries
        row["corrective_bytes"] = corr.nbytes()
    row["all_mean"], row["all_max"] = errs(rec, v, dg)
    row["val_mean"], row["val_max"] = errs(rec[va], v[va], dg)
    if full:
        row.update(interpolation(codec, v, z, faces, dg, far_pairs(z)))
    return row


def pca_at_bytes(train: np.ndarray, T: int, N: int, budget: int) -> int:
    """Largest PCA k whose float16 basis + float32 latents fit in `budget` bytes (>= 1)."""
    per_k = N * 3 * 2 + T * 4
    return max(1, min(len(train) - 1, (budget - N * 3 * 4) // per_k))


def fit_dynsurf(train: np.ndarray, val: np.ndarray | None, faces: np.ndarray, latent: int,
             **options: Any) -> tuple[DynsurfCodec, float]:
    t0 = time.perf_counter()
    codec = DynsurfCodec.fit(train, val, faces, FitConfig(latent_dim=latent, options=options))
    return codec, time.perf_counter() - t0


def free_bones_row(codec: DynsurfCodec, v: np.ndarray, va: np.ndarray, dg: float
                   ) -> dict[str, Any]:
    """The codec's skin with every frame's own least-squares affine bones stored as float32
    (no latent): a skinning decomposition in the SSDR family (affine, not rigid, bones)."""
    skin = codec._stored.to_skin(codec.num_bones)
    X = solve_bones(skin, v)
    M = skin.matrix()
    rec = np.stack([M @ X[t] for t in range(len(v))]).astype(np.float32)
    T, N, _ = v.shape
    per_vertex = sum(a.nbytes for a in codec._stored.arrays().values())
    total = per_vertex + T * codec.num_bones * 12 * 4
    row: dict[str, Any] = {"latent": 0, "decoder_bytes": per_vertex, "bytes": total,
                           "ratio": T * N * 12 / total, "bpvf": 8 * total / (T * N),
                           "kg": metrics.kg_error(v, rec)}
    row["all_mean"], row["all_max"] = errs(rec, v, dg)
    row["val_mean"], row["val_max"] = errs(rec[va], v[va], dg)
    return row


def draco_row(v: np.ndarray, va: np.ndarray, dg: float, limit_pct: float = 1.0
              ) -> dict[str, Any] | None:
    """Draco per frame (positions only, order preserved, compression level 7) at the
    smallest quantisation (8..16 bits) whose max error is <= `limit_pct` % of the diagonal;
    None without the DracoPy package."""
    try:
        import DracoPy
    except ImportError:
        return None
    T, N, _ = v.shape
    for bits in range(8, 17):
        blobs = [DracoPy.encode(v[t], quantization_bits=bits, compression_level=7,
                                preserve_order=True) for t in range(T)]
        rec = np.stack([np.asarray(DracoPy.decode(b).points, np.float32).reshape(N, 3)
                        for b in blobs])
        if errs(rec, v, dg)[1] <= limit_pct or bits == 16:
            break
    total = sum(len(b) for b in blobs)
    row: dict[str, Any] = {"latent": bits, "decoder_bytes": 0, "bytes": total,
                           "ratio": T * N * 12 / total, "bpvf": 8 * total / (T * N),
                           "kg": metrics.kg_error(v, rec)}
    row["all_mean"], row["all_max"] = errs(rec, v, dg)
    row["val_mean"], row["val_max"] = errs(rec[va], v[va], dg)
    return row


def fmt_row(name: str, r: dict[str, Any]) -> str:
    s = (f"{name:34s} {r['latent']:4d} {r['bytes']:9d} {r['ratio']:7.1f} {r['bpvf']:6.3f} "
         f"{r['kg']:6.3f} "
         f"{r['all_mean']:6.3f} {r['all_max']:6.3f} {r['val_mean']:6.3f} {r['val_max']:6.3f}")
    if "midpoint_pct" in r:
        s += (f" {r['midpoint_pct']:6.3f} {r['near_edge_mean_pct']:6.2f}"
              f" {r['path_edge_mean_pct']:6.2f}")
    if "fps_single" in r:
        s += f" {r['fps_single']:8.0f} {r['fps_batch']:8.0f}"
    if "fit_s" in r:
        s += f" {r['fit_s']:6.1f}"
    return s


HEADER = (f"{'model':34s} {'d':>4s} {'bytes':>9s} {'ratio':>7s} {'bpvf':>6s} {'KG':>6s} "
          f"{'mean%':>6s} {'max%':>6s} "
          f"{'vmean%':>6s} {'vmax%':>6s} {'mid%':>6s} {'edg10':>6s} {'edgFar':>6s} {'fps1':>8s} "
          f"{'fpsB':>8s} "
          f"{'fit_s':>6s}")


def run_capture(name: str, v: np.ndarray, faces: np.ndarray, latent: int, study: bool,
                results: dict[str, Any], before: bool = True) -> None:
    T, N, _ = v.shape
    tr, va = split(T)
    dg = diag(v)
    print(f"\n== {name}: {T} frames x {N} vertices, raw {T * N * 12} bytes, 2 shared cores")
    print(HEADER)
    rows: dict[str, Any] = {}
    # the configuration before the max-error target (the latent size from the RMS target
    # alone), then the default, same split and protocol
    if before:
        old, old_s = fit_dynsurf(v[tr], v[va], faces, latent, max_error=0)
        ro = evaluate(old, v, faces, tr, va, dg, full=False)
        ro["fit_s"], ro["bones"] = old_s, old.num_bones
        rows[f"dynsurf before max_error (K={old.num_bones}, d<={latent})"] = ro
    codec, fit_s = fit_dynsurf(v[tr], v[va], faces, latent)
    r = evaluate(codec, v, faces, tr, va, dg)
    r["fit_s"], r["bones"] = fit_s, codec.num_bones
    r["max_error_met_fit"] = bool(codec.fit_info.get("max_error_met", False))
    for key in ("latent_dim_rms", "latent_dim_budget", "kept", "ratio_fit"):
        r[key] = codec.fit_info.get(key)
    bare = DynsurfCodec(codec._stored, codec.num_bones, codec._x0, codec._basis_stored)
    if codec.corrective is not None:  # the same skin and latent without the corrective
        rows[f"dynsurf default, no corrective (d={codec.latent_dim})"] = evaluate(
            bare, v, faces, tr, va, dg, full=False)
    # frames the fit never saw: half of the held-out frames passed as validation
    seen, unseen = va[::2], va[1::2]
    cu, _ = fit_dynsurf(v[tr], v[seen], faces, latent)
    ru = evaluate(cu, v, faces, tr, seen, dg, full=False)
    ru["unseen_mean"], ru["unseen_max"] = errs(cu.decode(cu.encode(v[unseen])), v[unseen], dg)
    ru["kept"] = cu.fit_info.get("kept")
    rows[f"dynsurf default, half val unseen (d={cu.latent_dim})"] = ru
    rows["skin, free per-frame bones (SSDR-like)"] = free_bones_row(codec, v, va, dg)
    dr = draco_row(v, va, dg)
    if dr is not None:
        rows[f"draco per frame ({dr['latent']} bits)"] = dr
    vtr = v[tr]  # one array, so PCA reuses its SVD for every k
    pca32 = PCA(vtr, min(32, len(tr) - 1))
    zo, zp = codec.encode(v).astype(np.float32), pca32.encode(v).astype(np.float32)
    r["fps_single"], r["fps_batch"] = decode_fps(codec, zo)
    p32_single, p32_batch = decode_fps(pca32, zp)
    rows[f"dynsurf default (K={codec.num_bones}, d<={latent})"] = r
    kp = pca_at_bytes(v[tr], T, N, r["bytes"])
    pe = PCA(vtr, kp)
    rp = evaluate(pe, v, faces, tr, va, dg)
    rows[f"pca equal bytes (k={kp})"] = rp
    for k in range(kp + 1, len(tr)):
        pk = PCA(vtr, k)
        rk = evaluate(pk, v, faces, tr, va, dg, full=False)
        if rk["val_mean"] <= r["val_mean"]:  # same frame pairs as dynsurf for the paths
            rk.update(interpolation(pk, v, pk.encode(v), faces, dg, far_pairs(zo)))
            rows[f"pca equal val error (k={k})"] = rk
            break
    rp32 = evaluate(pca32, v, faces, tr, va, dg, full=False)
    rp32["fps_single"], rp32["fps_batch"] = p32_single, p32_batch
    rows["pca k=32 (speed reference)"] = rp32
    for d in (24, 32, 48):
        if d < codec.latent_dim:
            rows[f"dynsurf d={d} (same skin)"] = evaluate(truncated(codec, d), v, faces, tr, va, dg)
    if study:
        for K in (16, 24, 32, 48, 64):
            c, fs = fit_dynsurf(v[tr], v[va], faces, 64, bones=K, target=0)
            for d in (32, 48, 64):
                if d <= c.latent_dim:
                    rr = evaluate(truncated(c, d), v, faces, tr, va, dg, full=False)
                    rr["fit_s"] = fs
                    rows[f"study K={K} d={d}"] = rr
        c, fs = fit_dynsurf(v[tr], v[va], faces, 64, weights=2, target=0)
        rr = evaluate(truncated(c, 48), v, faces, tr, va, dg, full=False)
        rr["fit_s"] = fs
        rows["study J=2 weights d=48"] = rr
    for label, row in rows.items():
        print(fmt_row(label, row))
        if "unseen_max" in row:
            print(f"{'':34s} unseen frames: mean {row['unseen_mean']:.3f} %, "
                  f"max {row['unseen_max']:.3f} %")
    results[name] = {"frames": T, "vertices": N, "diag": dg, "rows": rows}


def run_max_error(name: str, v: np.ndarray, faces: np.ndarray, latent: int,
                  results: dict[str, Any], options: dict[str, Any], unseen: bool) -> None:
    """The worst-vertex table of issue 20: the default fit (plus `options`) on the study's
    split, errors over all frames (validation included), the ratio and bpvf paid, the bones
    it placed, and the floor under them (`free`: the same skin with every frame's own free
    bones, no latent); with `unseen`, the same fit with half of the held-out frames never
    seen."""
    T, N, _ = v.shape
    tr, va = split(T)
    dg = diag(v)
    rows: dict[str, Any] = {}
    runs = [("default", va)] + ([("half val unseen", va[::2])] if unseen else [])
    for label, seen in runs:
        t0, c0 = time.perf_counter(), time.process_time()
        codec = DynsurfCodec.fit(v[tr], v[seen], faces,
                                 FitConfig(latent_dim=latent, options=dict(options)))
        fit_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
        r = evaluate(codec, v, faces, tr, va, dg, full=False)
        info = codec.fit_info
        r.update(fit_s=fit_s, fit_cpu_s=cpu_s, bones=codec.num_bones,
                 bones_added=info.get("bones_added", 0), kept=info.get("kept"),
                 skin_max_pct=100 * float(info.get("skin_max_error", float("nan"))))
        free = free_bones_row(codec, v, va, dg)
        r["free_max"], r["free_val_max"] = free["all_max"], free["val_max"]
        if label != "default":
            unseen = va[1::2]
            r["unseen_mean"], r["unseen_max"] = errs(codec.decode(codec.encode(v[unseen])),
                                                     v[unseen], dg)
        rows[label] = r
        extra = (f" unseen max {r['unseen_max']:.3f} %" if "unseen_max" in r else "")
        print(f"{name:22s} {label:16s} K={codec.num_bones:3d} (+{r['bones_added']}) "
              f"d={r['latent']:3d} ratio {r['ratio']:6.1f}:1 bpvf {r['bpvf']:.3f} "
              f"KG {r['kg']:.3f} mean {r['all_mean']:.4f} % max {r['all_max']:.3f} % "
              f"(val {r['val_max']:.3f}) skin {r['skin_max_pct']:.3f} % free "
              f"{r['free_max']:.3f} % (val {r['free_val_max']:.3f}) kept {r['kept']} "
              f"fit {fit_s:.0f} s (CPU {cpu_s:.0f} s){extra}", flush=True)
    results[name] = {"frames": T, "vertices": N, "diag": dg, "options": options, "rows": rows}


def run_sample(path: Path, latent: int, results: dict[str, Any]) -> None:
    """Sample dataset (metres): 20% random frames held out, and one whole clip held out."""
    from dynsurf.data.dataset import Dataset

    ds = Dataset.open(path)
    seqs = {n: np.asarray(ds.motion(n).vertices, np.float32) for n in ds.motion_names}
    faces = np.asarray(ds.faces)
    v = np.concatenate(list(seqs.values()))
    T, N, _ = v.shape
    tr, va = split(T)
    dg = diag(v)
    print(f"\n== sample {path.name}: {T} frames x {N} vertices ({len(seqs)} clips), "
          f"raw {T * N * 12} bytes, diag {dg:.3f} m")
    old, old_s = fit_dynsurf(v[tr], v[va], faces, latent, max_error=0)
    ro = evaluate(old, v, faces, tr, va, dg, full=False)
    ro["fit_s"], ro["bones"] = old_s, old.num_bones
    codec, fit_s = fit_dynsurf(v[tr], v[va], faces, latent)
    r = evaluate(codec, v, faces, tr, va, dg)
    r["fit_s"], r["bones"] = fit_s, codec.num_bones
    z = codec.encode(v).astype(np.float32)
    pca32 = PCA(v[tr], 32)
    r["fps_single"], r["fps_batch"] = decode_fps(codec, z)
    r["pca32_fps_single"], r["pca32_fps_batch"] = decode_fps(pca32, pca32.encode(v))
    e = np.linalg.norm(codec.decode(z) - v, axis=-1)
    r["val_mean_mm"] = 1000 * float(e[va].mean())
    r["val_max_mm"] = 1000 * float(e[va].max())
    # held-out clip: fit on every other clip, encode the unseen one
    names = list(seqs)
    held = "dance_b" if "dance_b" in seqs else names[-1]
    rest = np.concatenate([seqs[n] for n in names if n != held])
    c2, _ = fit_dynsurf(rest, None, faces, latent)
    hv = seqs[held]
    he = np.linalg.norm(c2.decode(c2.encode(hv)) - hv, axis=-1)
    r["held_clip"] = held
    r["held_clip_mean_mm"], r["held_clip_max_mm"] = 1000 * float(he.mean()), 1000 * float(he.max())
    print(HEADER)
    print(fmt_row(f"dynsurf before max_error (K={old.num_bones})", ro))
    print(fmt_row(f"dynsurf default (K={codec.num_bones})", r))
    print(f"val mean {r['val_mean_mm']:.3f} mm (max {r['val_max_mm']:.2f} mm); held-out clip "
          f"{held!r}: mean {r['held_clip_mean_mm']:.3f} mm (max {r['held_clip_max_mm']:.2f} mm); "
          f"PCA-32 decode {r['pca32_fps_single']:.0f}/s single, "
          f"{r['pca32_fps_batch']:.0f}/s batched")
    results["sample"] = {"frames": T, "vertices": N, "diag": dg,
                         "rows": {"dynsurf before max_error": ro, "dynsurf default": r}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", default="samba,pdance,chickenCrossing")
    ap.add_argument("--latent", type=int, default=128, help="upper bound (as dynsurf train)")
    ap.add_argument("--study", action="store_true", help="also run the bones x latent grid")
    ap.add_argument("--out", type=Path, default=None, help="JSON path (default: results/...)")
    ap.add_argument("--sample", type=Path, default=None, help="a sample Dataset directory")
    ap.add_argument("--short", type=int, default=0,
                    help="also each capture cut to its first N frames (0 = no)")
    ap.add_argument("--no-full", action="store_true", help="only the short cuts")
    ap.add_argument("--no-before", action="store_true",
                    help="skip the fit with max_error=0 (the configuration before the target)")
    ap.add_argument("--max-error", action="store_true",
                    help="only the default fit's worst-vertex table (no PCA, Draco, speed)")
    ap.add_argument("--unseen", action="store_true",
                    help="--max-error: also the fit with half of the held-out frames unseen")
    ap.add_argument("--opt", action="append", default=[], metavar="KEY=VALUE",
                    help="a dynsurf option for --max-error (repeatable), e.g. grow=0")
    args = ap.parse_args()
    results: dict[str, Any] = {}
    opts = {k: float(x) if "." in x else int(x)
            for k, x in (o.split("=", 1) for o in args.opt)}
    for name in [s for s in args.datasets.split(",") if s]:
        v, f = load_capture(name)
        if args.max_error:
            if not args.no_full:
                run_max_error(name, v, f, args.latent, results, opts, args.unseen)
            if args.short:
                run_max_error(f"{name}[:{args.short}]",
                              centre(v[: args.short])[0].astype(np.float32), f, args.latent,
                              results, opts, args.unseen)
            continue
        if not args.no_full:
            run_capture(name, v, f, args.latent, args.study, results,
                        before=not args.no_before)
        if args.short:
            run_capture(f"{name}[:{args.short}]", centre(v[: args.short])[0].astype(np.float32),
                        f, args.latent, False, results, before=False)
    if args.sample is not None:
        run_sample(args.sample, args.latent, results)
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = args.out or RESULTS / ("dynsurf_study_grid.json" if args.study else
                                 "dynsurf_max_error.json" if args.max_error else
                                 "dynsurf_study.json")
    out.write_text(json.dumps(results, indent=2))
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
