"""The default codec's fit and encoding at scale (issue 12): serial vs task runners.

    .venv/bin/python benchmarks/dynsurf_fit_scale.py [--case low|full|samba|pdance|...]
        [--configs arrays,views,workers1,workers2] [--epochs E] [--heap]

Cases: `low` / `full` = the built-in sample (all 15 clips; 1,229 / 13,718 vertices), cached in
benchmarks/results/cache; `full5` = the full sample with 5 bodies (~5,000 frames, 830 MB);
a capture name = that real capture (../shared/data/NAME.npz, or
$DYNSURF_TEST_DATA), one motion. Configurations, each in its own process (its peak RSS is
its own):

  arrays    today's path: the training frames gathered into arrays, every pass in process
  views     frames memory-mapped (`frame_views`), passes as chunk tasks on a SerialRunner
  workers1  as views, on a local Dask cluster of one worker (`open_runner(workers=1,
            cluster_of_one=True)`); encoding through the runner too
  workers2  the same on two workers

Reports per configuration: fit and encode wall seconds, CPU seconds of this process, peak
RSS, the latent size, the final train error, and the largest latent difference from the
first configuration run (relative to the latents' range). Peak RSS counts the dataset pages
a memory-mapped read touched (the kernel can drop them: they are not the process's own
memory); `--heap` traces numpy's and Python's allocations instead (the heap peak; the fit
runs about twice as slow then). Prints a table, writes
benchmarks/results/dynsurf_fit_scale-CASE[-heap].json."""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
CACHE = RESULTS / "cache"
CONFIGS = ("arrays", "views", "workers1", "workers2")


def case_dataset(case: str) -> Path:
    """The dataset directory of `case` (built and cached on first use)."""
    from dynsurf.data.centre import centre
    from dynsurf.data.dataset import Dataset

    CACHE.mkdir(parents=True, exist_ok=True)
    if case in ("low", "full", "full5"):
        from dynsurf.data.sample.generate import build_sample

        path = CACHE / f"fitscale-sample-{case}-all.dataset"
        if not path.exists():
            build_sample(path, clips="all", resolution="low" if case == "low" else "full",
                         bodies=5 if case == "full5" else 1)
        return path
    data = Path(os.environ.get("DYNSURF_TEST_DATA", ROOT.parent / "shared" / "data"))
    path = CACHE / f"fitscale-{case}.dataset"
    if not path.exists():
        with np.load(data / f"{case}.npz") as z:
            v, f = z["vertices"].astype(np.float32), z["faces"].astype(np.int32)
        with Dataset.build(path, f, v.shape[1], fps=25.0, units="m") as ds:
            c, r = centre(v)
            ds.append_motion(case, c, r)
    return path


def run_one(dataset: Path, config: str, epochs: int | None, out: Path, heap: bool
            ) -> dict[str, Any]:
    """In this process: fit (and encode) `dataset` with `config`; timings and the latents
    (`heap`: numpy's and Python's peak allocation traced, which slows the fit)."""
    import tracemalloc

    from dynsurf.cluster import open_runner
    from dynsurf.codec.base import FitConfig
    from dynsurf.codec.skin.codec import DynsurfCodec
    from dynsurf.data.dataset import Dataset
    from dynsurf.model.train import encode_motions, frame_views, gather_frames, make_split

    workers = {"workers1": 1, "workers2": 2}.get(config)
    # one worker is a Dask worker too (cluster_of_one), not the in-process default
    ctx = open_runner(workers=workers, cluster_of_one=True) if workers else None
    runner = ctx.__enter__() if ctx is not None else None
    try:
        n_workers = 1 if runner is None else runner.workers  # while the cluster is up
        ds = Dataset.open(dataset)
        split = make_split(ds, 0.2, (), 0)
        cfg = FitConfig(seed=0, epochs=epochs, runner=runner)
        if heap:
            tracemalloc.start()
        t0, c0 = time.perf_counter(), time.process_time()
        if config == "arrays":
            train, val = gather_frames(ds, split)
            codec = DynsurfCodec.fit(train, val if len(val) else None, ds.faces, cfg)
        else:
            tv, vv = frame_views(ds, split)
            codec = DynsurfCodec.fit_view(tv, vv if len(vv) else None, ds.faces, cfg)
        fit_s, fit_cpu = time.perf_counter() - t0, time.process_time() - c0
        t0, c0 = time.perf_counter(), time.process_time()
        latents = encode_motions(codec, ds, runner)
        enc_s, enc_cpu = time.perf_counter() - t0, time.process_time() - c0
        heap_peak = tracemalloc.get_traced_memory()[1] if heap else None
    finally:
        if ctx is not None:
            ctx.__exit__(None, None, None)
    np.savez(out, **latents)
    final = codec.fit_info["history"][-1]
    return {
        "config": config, "workers": n_workers,
        "fit_s": round(fit_s, 2), "fit_cpu_s": round(fit_cpu, 2),
        "encode_s": round(enc_s, 3), "encode_cpu_s": round(enc_cpu, 3),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "heap_peak_mb": None if heap_peak is None else round(heap_peak / 1e6, 1),
        "latent_dim": codec.latent_dim, "bones": codec.num_bones,
        "sweeps": codec.fit_info.get("sweeps"),
        "train_error": final["train_error"], "val_error": final["val_error"],
        "frames": ds.total_frames, "vertices": ds.num_vertices,
        "dataset_mb": round(ds.total_frames * ds.num_vertices * 12 / 1e6, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="low")
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--epochs", type=int, default=None,
                    help="skin sweeps (default: the codec's 8, fewer on early stopping); a "
                         "count, not a time bound, so every configuration does the same work")
    ap.add_argument("--heap", action="store_true",
                    help="trace the allocations of the fit and encode (peak heap; slower)")
    ap.add_argument("--one", nargs=3, metavar=("DATASET", "CONFIG", "OUT"),
                    help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        ds, config, out = a.one
        print(json.dumps(run_one(Path(ds), config, a.epochs, Path(out), a.heap)))
        return
    dataset = case_dataset(a.case)
    rows: list[dict[str, Any]] = []
    ref: dict[str, np.ndarray] | None = None
    with tempfile.TemporaryDirectory() as tmp:
        for config in a.configs.split(","):
            out = Path(tmp) / f"{config}.npz"
            cmd = [sys.executable, __file__, "--one", str(dataset), config, str(out)]
            if a.epochs is not None:
                cmd += ["--epochs", str(a.epochs)]
            if a.heap:
                cmd += ["--heap"]
            res = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if res.returncode != 0:
                rows.append({"config": config, "failed": res.stderr.strip()[-500:]})
                continue
            row = json.loads(res.stdout.strip().splitlines()[-1])
            if "skipped" not in row:
                with np.load(out) as z:
                    lat = {k: z[k] for k in z.files}
                if ref is None:
                    ref = lat
                    row["max_latent_diff"] = 0.0
                else:
                    scale = max(float(np.abs(v).max()) for v in ref.values())
                    row["max_latent_diff"] = (max(
                        float(np.abs(lat[k] - ref[k]).max()) for k in ref) / scale
                        if all(lat[k].shape == ref[k].shape for k in ref) else None)
            rows.append(row)
            print(json.dumps(row), file=sys.stderr)
    head = ("config", "fit s", "fit cpu s", "encode s", "peak RSS MB", "heap peak MB", "d",
            "train err", "max |dz| rel")
    print(f"\ncase {a.case}: {dataset.name}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.1f}" + (", allocations traced" if a.heap else ""))
    print(" | ".join(head))
    for r in rows:
        if "skipped" in r or "failed" in r:
            print(f"{r['config']} | {r.get('skipped') or 'FAILED: ' + r['failed']}")
            continue
        print(" | ".join(str(x) for x in (
            r["config"], r["fit_s"], r["fit_cpu_s"], r["encode_s"], r["peak_rss_mb"],
            r["heap_peak_mb"] if r["heap_peak_mb"] is not None else "-", r["latent_dim"],
            f"{r['train_error']:.6g}", "other d" if r["max_latent_diff"] is None
            else f"{r['max_latent_diff']:.2e}")))
    RESULTS.mkdir(parents=True, exist_ok=True)
    out_json = RESULTS / f"dynsurf_fit_scale-{a.case}{'-heap' if a.heap else ''}.json"
    out_json.write_text(json.dumps({
        "case": a.case, "heap_traced": a.heap, "dataset": str(dataset), "cores": os.cpu_count(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "rows": rows,
    }, indent=2))
    print(f"wrote {out_json}")


if __name__ == "__main__":
    main()
