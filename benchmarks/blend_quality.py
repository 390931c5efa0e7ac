"""Blend quality of the default codec: today's latent lerp against the bone-space blend
(`DynsurfCodec.decode_mix`, codec/bone_blend.py), same codec, same frames, same run.

    PYTHONPATH=src .venv/bin/python benchmarks/blend_quality.py               # 3 captures
    PYTHONPATH=src .venv/bin/python benchmarks/blend_quality.py --sample DIR  # + a dataset

Per capture: the default codec fitted on all frames (frames centred on their centroid,
`dynsurf train` defaults), latents = its encoding. Measures (model/evaluate.py, the ones
`dynsurf eval` reports under `interpolation`): `far` = mean relative edge-length deviation of
the worst blend along the paths between the 3 most distant latent pairs (9 interior weights
each, relative to the blend of the decoded endpoints' edge lengths); `gap k` = mean vertex
error, % of the diagonal, of the half-way blend of frames t and t+k against the captured
frame t+k/2 (64 t spread over the capture), next to the vertex lerp of the two captured
frames. Goals (issue 11): far <= 5 %, gap 16 >= 30 % lower than the vertex lerp.
Writes benchmarks/results/blend_quality.json; with `--figure PNG`, pdance's interpolation
strip between its two most distant latents, latent lerp above, bone blend below (the figure
in docs/codec-dynsurf.md).

    PYTHONPATH=src .venv/bin/python benchmarks/blend_quality.py --captures pdance \
        --figure docs/images/blend_before_after.png"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf.codec.base import Codec, FitConfig
from dynsurf.codec.skin.codec import DynsurfCodec
from dynsurf.data.centre import centre
from dynsurf.model.evaluate import BLEND_GAPS, blend_figures, pooled_blend_figures

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
RESULTS = Path(__file__).resolve().parent / "results"
CAPTURES = ("samba", "pdance", "chickenCrossing")


def diagonal(v: np.ndarray) -> float:
    p = v.reshape(-1, 3)
    return float(np.linalg.norm(p.max(0).astype(np.float64) - p.min(0)))


def measure(codec: DynsurfCodec, seqs: list[np.ndarray], faces: np.ndarray) -> dict[str, Any]:
    """{lerp, bone} pooled blend figures over the sequences `(T, N, 3)`, plus timings."""
    out: dict[str, Any] = {}
    mixes = {"lerp": lambda z, w: Codec.decode_mix(codec, z, w), "bone": codec.decode_mix}
    for name, mix in mixes.items():
        t0 = time.perf_counter()
        rows = [blend_figures(mix, v, faces, codec.encode(v).astype(np.float32), diagonal(v))
                for v in seqs]
        out[name] = {**pooled_blend_figures(rows), "seconds": time.perf_counter() - t0}
    return out


def row(name: str, r: dict[str, Any]) -> str:
    cells = [f"{name:18s}"]
    for kind in ("lerp", "bone"):
        cells.append(f"{r[kind]['far_edge_deviation_pct']:7.2f}")
    for k in map(str, BLEND_GAPS):
        g = r["bone"]["gaps"][k]
        cells.append(f"{r['lerp']['gaps'][k]['mean_error_pct_diag']:7.3f} "
                     f"{g['mean_error_pct_diag']:7.3f} {g['vertex_lerp_mean_error_pct_diag']:7.3f}")
    g16 = r["bone"]["gaps"]["16"]
    gain = 1 - g16["mean_error_pct_diag"] / g16["vertex_lerp_mean_error_pct_diag"]
    cells.append(f"{100 * gain:6.1f}")
    return " ".join(cells)


HEADER = (f"{'capture':18s} {'farL%':>7s} {'farB%':>7s} "
          + " ".join(" ".join(f"{f'g{k}{kind}%':>7s}" for kind in "LBV") for k in BLEND_GAPS)
          + f" {'gain16':>6s}")


def figure(codec: DynsurfCodec, v: np.ndarray, faces: np.ndarray, path: Path) -> None:
    """Interpolation strips (latent lerp above, `decode_mix` below) between the two most
    distant latents of frames `v` `(T, N, 3)`, written as one PNG."""
    from types import SimpleNamespace

    import imageio.v3 as iio

    from dynsurf.model.evaluate import far_latent_pairs
    from dynsurf.view.offline import interpolation_strip

    z = codec.encode(v).astype(np.float32)
    a, b = far_latent_pairs(z, 1)[0]

    class Lerp:
        def decode_mix(self, lat: np.ndarray, w: np.ndarray) -> np.ndarray:
            return Codec.decode_mix(codec, lat, w)

    rows = []
    for mixer in (Lerp(), codec):
        ch = SimpleNamespace(codec=mixer, latents={"s": z}, up_axis="y", faces=faces,
                             roots={"s": np.zeros((len(z), 3), np.float32)},
                             num_vertices=v.shape[1], frames=lambda _name: len(z))
        rows.append(interpolation_strip(ch, ("s", a), ("s", b), steps=7, size=(1400, 360)))
    iio.imwrite(path, np.concatenate(rows, axis=0), extension=".png")
    print(f"wrote {path} (frames {a} -> {b})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--captures", default=",".join(CAPTURES))
    ap.add_argument("--sample", type=Path, default=None, help="a dataset directory to add")
    ap.add_argument("--figure", type=Path, default=None, help="PNG of pdance's far strip")
    args = ap.parse_args()
    results: dict[str, Any] = {}
    print("far = worst mean edge-length deviation on the far-pair paths; gK = half-way blend of "
          "t, t+K vs t+K/2 (% diag); L = latent lerp, B = bone blend, V = vertex lerp; "
          "gain16 = 1 - B/V at K=16")
    print(HEADER)
    jobs: list[tuple[str, list[np.ndarray], np.ndarray]] = []
    for name in [c for c in args.captures.split(",") if c]:
        with np.load(DATA / f"{name}.npz") as z:
            v, f = centre(z["vertices"].astype(np.float32))[0].astype(np.float32), z["faces"]
        jobs.append((name, [v], np.asarray(f, np.int64)))
    if args.sample is not None:
        from dynsurf.data.dataset import Dataset

        ds = Dataset.open(args.sample)
        jobs.append(("sample", [np.asarray(ds.motion(n).vertices, np.float32)
                                for n in ds.motion_names], np.asarray(ds.faces, np.int64)))
    for name, seqs, faces in jobs:
        t0 = time.perf_counter()
        codec = DynsurfCodec.fit(np.concatenate(seqs), None, faces, FitConfig(latent_dim=128))
        fit_s = time.perf_counter() - t0
        r = measure(codec, seqs, faces)
        r.update({"frames": int(sum(len(s) for s in seqs)), "vertices": int(seqs[0].shape[1]),
                  "bones": codec.num_bones, "latent": codec.latent_dim, "fit_s": fit_s})
        results[name] = r
        print(row(name, r), flush=True)
        if args.figure is not None and name == "pdance":
            figure(codec, seqs[0], faces, args.figure)
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / "blend_quality.json"
    out.write_text(json.dumps(results, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
