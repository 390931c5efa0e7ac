"""How long `dynsurf sample` takes: full and low resolution, with anny's model-data cache cold
(a fresh machine or CI) and warm, the model build timed apart from the posing.

    .venv/bin/python benchmarks/sample_build.py [--clips all] [--skip-cold]

Each configuration runs in a fresh process; wall and CPU seconds are both reported (on a
shared machine the CPU time is the steadier figure). "cold" points ANNY_CACHE_DIR at an empty
folder, so anny parses its MakeHuman assets again (the one-off first build); "warm" reuses
that folder. Writes benchmarks/results/sample_build.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from rich.console import Console
from rich.table import Table

CHILD = r"""
import json, sys, time, tempfile, pathlib
t0 = time.perf_counter(); c0 = time.process_time()
from dynsurf.data.sample import body
body.load_model(sys.argv[1])
t1 = time.perf_counter(); c1 = time.process_time()
from dynsurf.data.sample.generate import build_sample
from dynsurf.data.dataset import Dataset
out = pathlib.Path(tempfile.mkdtemp()) / "sample"
build_sample(out, clips=sys.argv[2], resolution=sys.argv[1])
t2 = time.perf_counter(); c2 = time.process_time()
ds = Dataset.open(out)
print(json.dumps({"model_s": t1 - t0, "model_cpu_s": c1 - c0, "pose_s": t2 - t1,
                  "pose_cpu_s": c2 - c1, "frames": ds.total_frames,
                  "sequences": len(ds), "vertices": ds.num_vertices,
                  "size_mb": ds.size_on_disk() / 1e6}))
import shutil; shutil.rmtree(out.parent)
"""


def run(resolution: str, clips: str, cache: Path) -> dict:
    env = dict(os.environ, ANNY_CACHE_DIR=str(cache), OMP_NUM_THREADS="2")
    p = subprocess.run([sys.executable, "-c", CHILD, resolution, clips], env=env,
                       capture_output=True, text=True, timeout=1800)
    if p.returncode:
        raise RuntimeError(p.stderr[-2000:])
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default="all")
    ap.add_argument("--skip-cold", action="store_true",
                    help="use the default anny cache as is (no one-off build timed)")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) if not args.skip_cold else Path(
            os.environ.get("ANNY_CACHE_DIR", Path.home() / ".cache" / "anny"))
        plan = [("low", "warm"), ("full", "warm")]
        if not args.skip_cold:
            # low first: its cold build parses the assets; full then derives its own topology
            plan = [("low", "cold"), ("low", "warm"), ("full", "cold (assets cached)"),
                    ("full", "warm")]
        for resolution, cache_state in plan:
            r = run(resolution, args.clips, cache)
            r.update(resolution=resolution, cache=cache_state, clips=args.clips,
                     total_s=r["model_s"] + r["pose_s"])
            rows.append(r)
            print(json.dumps(r), flush=True)
    table = Table(title=f"dynsurf sample build times (clips={args.clips}, {os.cpu_count()} cores)")
    for col in ("resolution", "anny cache", "model build s (cpu)", "posing s (cpu)",
                "total s", "frames", "vertices", "size MB"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(r["resolution"], r["cache"], f"{r['model_s']:.1f} ({r['model_cpu_s']:.1f})",
                      f"{r['pose_s']:.1f} ({r['pose_cpu_s']:.1f})", f"{r['total_s']:.1f}",
                      str(r["frames"]), str(r["vertices"]), f"{r['size_mb']:.0f}")
    Console(width=120).print(table)
    out = Path(__file__).resolve().parent / "results" / "sample_build.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"cpu_count": os.cpu_count(), "runs": rows}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
