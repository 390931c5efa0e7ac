"""`dynsurf demo --quick --headless`: time of the first run (every stage built) and of the
second run on the same directory (every stage cached; goal: under 5 s).

    .venv/bin/python benchmarks/demo_cache.py [--repeats 3]

Runs the demo's library call (`run_demo`) with the quick test settings of tests/test_demo.py
in a temporary directory, then re-runs it `--repeats` times. Prints a table, writes
benchmarks/results/demo_cache.json."""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from dynsurf.demo import DemoConfig, run_demo

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "demo_cache.json"
GOAL_CACHED_S = 5.0


def config(out: Path) -> DemoConfig:
    return DemoConfig(out=out, quick=True, headless=True, minutes=0.1,
                      script="walk 1s, run 1s, jump 10f", video_size=(96, 72))


def timed(out: Path) -> tuple[float, dict[str, str]]:
    t = time.perf_counter()
    result = run_demo(config(out))
    return time.perf_counter() - t, {n: r.status for n, r in result.stages.items()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rows: list[tuple[str, float, dict[str, str]]] = []
    with tempfile.TemporaryDirectory(prefix="dynsurf-demo-bench-") as tmp:
        out = Path(tmp) / "dynsurf-demo"
        first, statuses = timed(out)
        rows.append(("first", first, statuses))
        for i in range(args.repeats):
            dt, statuses = timed(out)
            if set(statuses.values()) != {"cached"}:
                raise SystemExit(f"run {i + 2} rebuilt stages: {statuses}")
            rows.append((f"cached {i + 1}", dt, statuses))
    load = os.getloadavg()[0]
    print(f"demo --quick --headless; cpu_count={os.cpu_count()} load={load:.1f}")
    print(f"{'run':>10} {'seconds':>8}  stages")
    for run, seconds, stages in rows:
        built = sorted(n for n, s in stages.items() if s == "built")
        print(f"{run:>10} {seconds:>8.2f}  built: {', '.join(built) or '-'}")
    cached = [seconds for _, seconds, _ in rows[1:]]
    worst = max(cached) if cached else float("nan")
    print(f"worst cached run {worst:.2f} s (goal < {GOAL_CACHED_S:.0f} s): "
          f"{'met' if worst < GOAL_CACHED_S else 'NOT met'}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"benchmark": "demo_cache", "goal_cached_s": GOAL_CACHED_S,
                                   "cpu_count": os.cpu_count(), "load_avg_1min": load,
                                   "rows": [{"run": r, "seconds": t, "stages": st}
                                            for r, t, st in rows]}, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
