"""Decode speed (frames/s) of every codec, one frame at a time and in batches.

    .venv/bin/python benchmarks/decode_speed.py [--codecs pca,paper,ae,dynsurf] [--seconds 2]

Two meshes: a 13,718-vertex one (the full-resolution sample when it is cached in
benchmarks/results/cache/sample-full.dataset; otherwise codecs of that size fitted to random
frames / randomly initialised, which is fine for SPEED only: decoding cost does not depend
on the weights) and samba (9,971 vertices, codecs fitted briefly on the real capture).
Writes benchmarks/results/decode_speed.json."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
RESULTS = ROOT / "benchmarks" / "results"
FULL_SAMPLE = RESULTS / "cache" / "sample-full.dataset"
LATENT = {"pca": 32, "paper": 128, "ae": 128, "dynsurf": 64}


def frames_per_second(fn, seconds: float, per_call: int) -> float:
    fn()  # warm up
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n * per_call / (time.perf_counter() - t0)


def fitted_codec(name: str, frames: np.ndarray, faces: np.ndarray, device: str):
    """A codec of the given size fitted briefly (weights matter little for speed)."""
    from dynsurf.codec.base import FitConfig
    from dynsurf.codec.registry import get_codec_class

    cls = get_codec_class(name)
    cfg = FitConfig(latent_dim=min(LATENT[name], len(frames) - 1), epochs=1, seed=0,
                    device=device)
    if name == "dynsurf":
        cfg.epochs = 2
    return cls.fit(frames, None, faces, cfg)


def random_codec(name: str, num_vertices: int):
    """A randomly initialised codec with `num_vertices` vertices (speed only)."""
    from dynsurf.codec.base import FitConfig

    if name == "pca":
        from dynsurf.codec.pca import PCACodec

        rng = np.random.default_rng(0)
        x = rng.normal(size=(LATENT[name] + 8, num_vertices, 3)).astype(np.float32)
        return PCACodec.fit(x, None, np.zeros((1, 3), np.int32), FitConfig(latent_dim=32))
    if name in ("paper", "ae"):
        import torch

        from dynsurf.codec.dense import DenseAutoencoder
        from dynsurf.codec.registry import get_codec_class

        cls = get_codec_class(name)
        torch.manual_seed(0)
        net = DenseAutoencoder(3 * num_vertices, LATENT[name], (300, 128), cls.variational)
        return cls(net, np.zeros(3 * num_vertices, np.float32), 1.0, {"dtype": "float32"})
    return None


def measure(codec, seconds: float, batch: int) -> dict:
    rng = np.random.default_rng(1)
    z = rng.normal(size=(batch, codec.latent_dim)).astype(np.float32)
    single = frames_per_second(lambda: codec.decode(z[0]), seconds, 1)
    batched = frames_per_second(lambda: codec.decode(z), seconds, batch)
    return {"single_fps": single, "batched_fps": batched, "batch": batch,
            "decoder_bytes": codec.nbytes(), "latent_dim": codec.latent_dim,
            "vertices": codec.num_vertices}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--codecs", default="pca,paper,ae,dynsurf")
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1: a player decodes on one thread; more threads "
                    "slow single-frame decode down on a busy machine)")
    a = ap.parse_args()
    sys.path.insert(0, str(ROOT / "src"))
    import torch

    torch.set_num_threads(a.threads)

    from dynsurf.codec.registry import CodecUnavailableError

    rows, notes = [], []
    meshes = []
    if FULL_SAMPLE.exists():
        from dynsurf.data.dataset import Dataset

        ds = Dataset.open(FULL_SAMPLE)
        v = np.concatenate([np.asarray(s.vertices) for s in ds])
        meshes.append(("sample-full", v, ds.faces, "fitted to the full-resolution sample"))
    else:
        meshes.append(("13718-vertex", None, None, "random weights (speed only)"))
        notes.append("full-resolution sample not cached: 13,718-vertex codecs are random "
                     "(PCA fitted to random frames, nets randomly initialised), SPEED ONLY")
    with np.load(SHARED / "samba.npz") as zf:
        sv = zf["vertices"].astype(np.float32)
        meshes.append(("samba", sv - sv.mean(axis=1, keepdims=True), zf["faces"],
                       "fitted briefly to samba"))
    for mesh, frames, faces, how in meshes:
        for name in [c for c in a.codecs.split(",") if c]:
            try:
                if frames is None:
                    codec = random_codec(name, 13718)
                    if codec is None:
                        notes.append(f"{mesh}/{name}: needs real data to fit, not measured")
                        continue
                else:
                    codec = fitted_codec(name, frames, faces, a.device)
            except CodecUnavailableError as e:
                notes.append(f"{mesh}/{name}: {e}")
                continue
            if hasattr(codec, "to"):
                codec.to(a.device)
            r = {"mesh": mesh, "codec": name, "weights": how, **measure(codec, a.seconds, a.batch)}
            rows.append(r)
            print(f"{mesh:<14}{name:<9}{r['vertices']:>7} verts  d={r['latent_dim']:<4}"
                  f"single {r['single_fps']:>9.0f} fps   batch {a.batch} "
                  f"{r['batched_fps']:>9.0f} fps   decoder {r['decoder_bytes'] / 1e6:.2f} MB",
                  flush=True)
    for n in notes:
        print("note:", n)
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / "decode_speed.json"
    out.write_text(json.dumps({
        "benchmark": "decode_speed", "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "device": a.device, "torch_threads": torch.get_num_threads(),
        "load_average": os.getloadavg(), "notes": notes,
        "rows": rows}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
