"""Build (once, cached) a sample Character bundle for the synthesis benchmarks: the sample
dataset -> a codec -> the motion graph -> the bundle, each through its library call."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "benchmarks" / "results" / "cache"


def sample_character(resolution: str = "low", codec: str = "pca", latent: int = 32,
                     minutes: float | None = None, rebuild: bool = False,
                     clips: str | None = None) -> Path:
    """Path of the cached character `sample-<resolution>-<codec>-<latent>` (with `-<clips>`
    for other clips than the sample's default), built if absent."""
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.data.dataset import Dataset
    from dynsurf.data.sample.generate import build_sample
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model

    tag = f"sample-{resolution}-{codec}-{latent}" + (f"-{clips.replace(',', '+')}" if clips else "")
    char = CACHE / f"{tag}.character"
    if char.exists() and not rebuild:
        return char
    CACHE.mkdir(parents=True, exist_ok=True)
    ds_path = CACHE / (f"sample-{resolution}.dataset" if not clips
                       else f"sample-{resolution}-{clips.replace(',', '+')}.dataset")
    t0 = time.perf_counter()
    if not ds_path.exists() or rebuild:
        build_sample(ds_path, resolution=resolution, overwrite=True,
                     **({"clips": clips} if clips else {}))
    model = CACHE / f"{tag}.model"
    cfg = FitConfig(latent_dim=latent, minutes=minutes, seed=0)
    train_model(Dataset.open(ds_path), model, codec_name=codec, config=cfg, overwrite=True)
    graph = CACHE / f"{tag}.graph"
    save_graph(build_graph(open_input(model)).graph, graph, overwrite=True)
    build_bundle(model, graph, char, overwrite=True)
    print(f"built {char} in {time.perf_counter() - t0:.1f} s")
    return char


def add_character_args(ap: argparse.ArgumentParser, what: str) -> None:
    """The options of the benchmarks that measure one character: a bundle, or the sample's."""
    ap.add_argument("--character", type=Path, help=f"bundle to {what} (default: the sample)")
    ap.add_argument("--codec", default="dynsurf", help="codec of the sample character")
    ap.add_argument("--latent", type=int, default=128)
    ap.add_argument("--minutes", type=float, default=3.0, help="training budget if building")
    ap.add_argument("--resolution", default="full", help="sample resolution: full | low")


def character_from_args(args: argparse.Namespace) -> Path:
    return args.character or sample_character(args.resolution, args.codec, args.latent,
                                              minutes=args.minutes)
