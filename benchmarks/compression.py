"""Rate-distortion of every codec on every real capture and the low-res sample.

    .venv/bin/python benchmarks/compression.py [--minutes 1] [--codecs pca-8,paper,...]
        [--datasets samba,pdance,chickenCrossing,sample-low] [--device auto]

Each capture in ../shared/data becomes a one-sequence dataset; the sample is built with
`dynsurf.data.sample` (cached in benchmarks/results/cache). Every codec is trained through
`dynsurf.model.train.train_model` (20 % random validation frames, seed 0) and measured with
`dynsurf.model.evaluate.evaluate`. Prints a table, writes benchmarks/results/compression.json
(rows usable as `dynsurf eval --sweep-json`) and benchmarks/results/compression.png."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
RESULTS = ROOT / "benchmarks" / "results"
CACHE = RESULTS / "cache"

#: label -> (registry name, latent dim, options); neural codecs get the --minutes budget
CODEC_SPECS: dict[str, tuple[str, int, dict]] = {
    "pca-8": ("pca", 8, {}),
    "pca-16": ("pca", 16, {}),
    "pca-32": ("pca", 32, {}),
    "pca-64": ("pca", 64, {}),
    "paper": ("paper", 128, {}),
    "paper-adam": ("paper", 128, {"optimizer": "adam"}),
    "ae-adam": ("ae", 128, {"optimizer": "adam"}),
    "dynsurf": ("dynsurf", 64, {}),
}
DEFAULT_CODECS = "pca-8,pca-16,pca-32,pca-64,paper,paper-adam,ae-adam,dynsurf"
DEFAULT_DATASETS = "samba,pdance,chickenCrossing,sample-low"


def capture_dataset(name: str, work: Path):
    from dynsurf.data.centre import centre
    from dynsurf.data.dataset import Dataset

    with np.load(SHARED / f"{name}.npz") as z:
        v, f = z["vertices"].astype(np.float32), z["faces"].astype(np.int32)
    path = work / name
    units = "m" if name != "chickenCrossing" else "units"
    with Dataset.build(path, f, v.shape[1], fps=25.0, units=units, name=name) as ds:
        c, r = centre(v)
        ds.append_motion(name, c, r)
    return Dataset.open(path)


def sample_dataset(resolution: str):
    from dynsurf.data.dataset import Dataset

    path = CACHE / f"sample-{resolution}.dataset"
    if not path.exists():
        from dynsurf.data.sample.generate import build_sample

        CACHE.mkdir(parents=True, exist_ok=True)
        build_sample(path, resolution=resolution, overwrite=True)
    return Dataset.open(path)


def spec(label: str) -> tuple[str, int, dict]:
    """(codec, latent, options) of a label; `LABEL@D` overrides the latent size (sweeps)."""
    base, _, d = label.partition("@")
    codec, latent, opts = CODEC_SPECS[base]
    return codec, int(d) if d else latent, opts


def run_one(ds, name: str, label: str, minutes: float, device: str, work: Path,
            epochs: int | None = None) -> dict | None:
    from dynsurf.codec.base import FitConfig
    from dynsurf.codec.registry import CodecUnavailableError, get_codec_class
    from dynsurf.model.evaluate import evaluate
    from dynsurf.model.store import load_model
    from dynsurf.model.train import train_model

    codec, latent, opts = spec(label)
    try:
        get_codec_class(codec)
    except CodecUnavailableError as e:
        print(f"  skip {label}: {e}")
        return None
    cfg = FitConfig(latent_dim=latent, seed=0, device=device, options=dict(opts),
                    minutes=minutes if codec != "pca" else None,
                    epochs=epochs if codec in ("paper", "ae") else None)
    out = work / f"{name}-{label.replace('@', '-d')}.model"
    t0 = time.perf_counter()
    train_model(ds, out, codec_name=codec, config=cfg, val_fraction=0.2, overwrite=True)
    train_s = time.perf_counter() - t0
    m = load_model(out)
    r = evaluate(m, ds, hausdorff_frames=4, interpolation_pairs=32)
    o, z, tr = r["overall"], r["sizes"], m.meta["training"]
    val = o.get("validation") or {}
    return {
        "dataset": name, "vertices": ds.num_vertices, "frames": ds.total_frames,
        "codec": codec, "label": label, "latent_dim": m.latent_dim, "options": opts,
        "train_s": round(train_s, 1), "epochs": tr.get("epochs"),
        "stopped": tr.get("stopped"),
        "decoder_bytes": z["decoder_bytes"], "latent_bytes": z["latent_bytes"],
        "total_bytes": z["total_bytes"], "raw_float32_bytes": z["raw_float32_bytes"],
        "ratio_raw": z["ratio_raw"], "ratio_obj": z["ratio_obj"],
        "mean_pct_all": o["all"]["mean_error_pct_diag"],
        "max_pct_all": o["all"]["max_error_pct_diag"],
        "mean_pct_validation": val.get("mean_error_pct_diag"),
        "max_pct_validation": val.get("max_error_pct_diag"),
        "hausdorff_pct_all": o["all"]["hausdorff_pct_diag"],
        "kg_all": o["all"]["kg"],
        "interp_pct": (r["interpolation"] or {}).get("mean_error_pct_diag"),
    }


def print_table(rows: list[dict]) -> None:
    head = (f"{'dataset':<16}{'codec':<12}{'d':>4}{'train s':>8}{'decoder MB':>11}"
            f"{'total MB':>9}{'raw:1':>7}{'obj:1':>7}{'mean%all':>9}{'max%all':>8}"
            f"{'mean%val':>9}{'max%val':>8}{'haus%':>7}{'KG':>7}{'interp%':>8}")
    print(head)
    print("-" * len(head))

    def f(v, w, p=3):
        return f"{'-':>{w}}" if v is None else f"{v:>{w}.{p}g}"

    for r in rows:
        print(f"{r['dataset']:<16}{r['label']:<12}{r['latent_dim']:>4}{r['train_s']:>8.0f}"
              f"{r['decoder_bytes'] / 1e6:>11.3f}{r['total_bytes'] / 1e6:>9.3f}"
              f"{f(r['ratio_raw'], 7)}{f(r['ratio_obj'], 7)}{f(r['mean_pct_all'], 9)}"
              f"{f(r['max_pct_all'], 8)}{f(r['mean_pct_validation'], 9)}"
              f"{f(r['max_pct_validation'], 8)}{f(r['hausdorff_pct_all'], 7)}"
              f"{f(r['kg_all'], 7)}{f(r['interp_pct'], 8)}")


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["dataset"] for r in rows))
    fig, axes = plt.subplots(1, len(names), figsize=(4.5 * len(names), 4), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        sub = [r for r in rows if r["dataset"] == name]
        def group(r: dict) -> str:
            return "pca" if r["codec"] == "pca" else r["label"].partition("@")[0]

        for codec in dict.fromkeys(group(r) for r in sub):
            pts = sorted((r["total_bytes"], r["mean_pct_all"], r["label"]) for r in sub
                         if group(r) == codec)
            ax.plot([p[0] / 1e6 for p in pts], [p[1] for p in pts], "o-", label=codec)
            for x, y, lab in pts:
                ax.annotate(lab, (x / 1e6, y), fontsize=6)
        raw = sub[0]["raw_float32_bytes"] / 1e6
        ax.axvline(raw, color="grey", ls="--", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{name} (raw float32 {raw:.1f} MB)")
        ax.set_xlabel("model size [MB] (decoder + latents + roots)")
        ax.set_ylabel("mean vertex error [% diagonal]")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=1.0,
                    help="training budget per neural codec per dataset")
    ap.add_argument("--codecs", default=DEFAULT_CODECS)
    ap.add_argument("--datasets", default=DEFAULT_DATASETS)
    ap.add_argument("--latents", default="",
                    help="latent sizes to sweep for every non-PCA codec, e.g. 16,64,128,256 "
                    "(the paper's Table 1); labels become CODEC@D")
    ap.add_argument("--epochs", type=int, default=None,
                    help="epoch budget for paper/ae (with --minutes: the first reached stops)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1 is ~3x faster than 2 on a busy 2-core machine)")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--out", default=str(RESULTS / "compression.json"))
    a = ap.parse_args()
    sys.path.insert(0, str(ROOT / "src"))
    import torch

    torch.set_num_threads(a.threads)
    labels = [c for c in a.codecs.split(",") if c]
    unknown = {c.partition("@")[0] for c in labels} - set(CODEC_SPECS)
    if unknown:
        ap.error(f"unknown codec label(s) {sorted(unknown)}; known: {', '.join(CODEC_SPECS)}")
    if a.latents:
        sizes = [int(x) for x in a.latents.split(",") if x]
        labels = [lab if CODEC_SPECS[lab.partition("@")[0]][0] == "pca" else f"{lab}@{d}"
                  for lab in labels for d in ([None] if lab.startswith("pca") else sizes)]
    RESULTS.mkdir(parents=True, exist_ok=True)
    rows, notes = [], []
    with tempfile.TemporaryDirectory(prefix="dynsurf-bench-") as tmp:
        work = Path(tmp)
        for name in [d for d in a.datasets.split(",") if d]:
            try:
                ds = (sample_dataset(name.split("-", 1)[1]) if name.startswith("sample-")
                      else capture_dataset(name, work))
            except Exception as e:  # noqa: BLE001 - report and continue with the others
                notes.append(f"{name}: not measured ({type(e).__name__}: {e})")
                print(f"[{name}] not available: {e}")
                continue
            print(f"[{name}] {ds.num_vertices} vertices, {ds.total_frames} frames")
            for label in labels:
                t0 = time.perf_counter()
                row = run_one(ds, name, label, a.minutes, a.device, work, a.epochs)
                if row is None:
                    notes.append(f"{name}/{label}: codec unavailable")
                    continue
                rows.append(row)
                print(f"  {label}: {row['mean_pct_all']:.3g} % diag, {row['ratio_raw']:.3g}:1 "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
    print()
    print_table(rows)
    for n in notes:
        print("note:", n)
    out = Path(a.out)
    meta = {"benchmark": "compression", "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "minutes_per_codec": a.minutes, "epochs": a.epochs, "threads": a.threads,
            "load_average": os.getloadavg(),
            "device": a.device, "notes": notes,
            "error": "mean/max per-vertex error in % of the sequence's bbox diagonal",
            "total_bytes": "decoder (as stored) + latents (float32) + root trajectory"}
    out.write_text(json.dumps({**meta, "rows": rows}, indent=2))
    if rows:
        plot(rows, out.with_suffix(".png"))
    print(f"wrote {out} and {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
