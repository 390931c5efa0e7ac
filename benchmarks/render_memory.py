"""Peak memory of `dynsurf render` against the length of the animation (goal: flat; frames
are streamed to the encoder, see docs/synthesis.md "Bounds").

Renders `walk Ns` for several N in a fresh subprocess each and reads the child's peak RSS
(`os.wait4`), then prints a table and writes benchmarks/results/render_memory.json.

Run: .venv/bin/python benchmarks/render_memory.py [--character PATH] [--size 64x48]
     [--seconds 10 60 300]"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _character import ROOT, sample_character  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "render_memory.json"


def peak_rss_mb(args: list[str]) -> tuple[float, float]:
    """(peak RSS in MB, wall seconds) of `dynsurf ARGS` in a child process."""
    t = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "dynsurf.cli", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"render failed: {err}")
    return usage.ru_maxrss / 1024.0, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--character", type=Path, help="bundle (default: the low-res PCA sample)")
    ap.add_argument("--size", default="64x48")
    ap.add_argument("--seconds", type=float, nargs="+", default=[10, 60, 300])
    args = ap.parse_args()
    char = args.character or sample_character("low", "pca", 32)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in args.seconds:
            rss, wall = peak_rss_mb(["render", str(char), "--script", f"walk {s:g}s", "-o",
                                     f"{tmp}/run.mp4", "--size", args.size, "--overwrite",
                                     "--quiet"])
            rows.append({"seconds": s, "peak_rss_mb": round(rss, 1), "wall_s": round(wall, 1)})
    print(f"{'animation':>10}  {'peak RSS':>9}  {'wall':>7}")
    for r in rows:
        print(f"{r['seconds']:>8g} s  {r['peak_rss_mb']:>6.1f} MB  {r['wall_s']:>5.1f} s")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"character": str(char), "size": args.size, "runs": rows},
                                  indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
