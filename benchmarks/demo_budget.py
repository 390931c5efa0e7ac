"""What the demo's model stage costs past its budget's end (docs/demo.md, "The model stage's
budget"): the demo's dataset (full or `--quick`) trained by `train_in_budget` with budgets
that end at once (only the setup before the first sweep, then the remainder the deadline
cannot cut: the bone PCA, the round-trip errors, encoding, writing) and with the demo's own
budget, each with no extra load and again beside `--busy` busy-loop processes (a `stress`-like
load: each spins on a core until the run ends). Prints a table (wall and CPU seconds of the
stage, how far past its budget it ended) and writes JSON.

    python benchmarks/demo_budget.py [--quick] [--busy 4] [--out DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def busy_loops(count: int) -> Iterator[None]:
    """`count` processes spinning on the CPU while inside; each ended by its own pid."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
             for _ in range(count)]
    try:
        time.sleep(0.5 if count else 0.0)  # let them start spinning
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the --quick demo's dataset")
    ap.add_argument("--busy", type=int, default=4, help="busy-loop processes of the loaded runs")
    ap.add_argument("--out", type=Path, default=Path("/tmp/dynsurf-demo-budget"))
    ap.add_argument("--json", type=Path, default=Path("benchmarks/demo_budget.json"))
    args = ap.parse_args()

    from dynsurf.data.sample.generate import build_sample
    from dynsurf.demo import DemoConfig, Reporter, train_in_budget
    from dynsurf.model.store import read_model_json

    base = DemoConfig(out=args.out, quick=args.quick).resolved()
    data = args.out / "dataset"
    if not (data / "dataset.json").is_file():
        build_sample(data, clips=str(base.clips), resolution=base.resolution, seed=base.seed,
                     overwrite=True)
    rows = []
    budgets = (("ends at once", 0.01 / 60), ("demo budget", base.minutes))
    for busy in (0, args.busy):
        for label, minutes in budgets:
            c = DemoConfig(out=args.out, quick=args.quick, minutes=minutes).resolved()
            with busy_loops(busy):
                load0 = os.getloadavg()[0]
                wall, cpu = time.perf_counter(), time.process_time()
                train_in_budget(data, args.out / "model", c, Reporter())
                wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
                load1 = os.getloadavg()[0]
            t = read_model_json(args.out / "model")["training"]
            budget = 60.0 * float(minutes or 0)
            rows.append({"run": label, "busy": busy, "budget_s": budget, "wall_s": wall,
                         "cpu_s": cpu, "over_pct": 100.0 * (wall - budget) / budget,
                         "load_average": [load0, load1], "sweeps": t.get("sweeps"),
                         "stopped": t.get("stopped"),
                         "max_error_cut": bool(t.get("max_error_cut"))})
    print(f"demo dataset {'quick' if args.quick else 'full'}, {os.cpu_count()} cores",
          file=sys.stderr)
    print(f"{'run':14} {'busy':>4} {'load':>9} {'budget s':>9} {'wall s':>8} {'past %':>7} "
          f"{'CPU s':>7} {'sweeps':>6} {'cut':>4}")
    for r in rows:
        past = "-" if r["budget_s"] < 1 else f"{r['over_pct']:+.1f}"
        load = "{:.0f}-{:.0f}".format(*r["load_average"])
        print(f"{r['run']:14} {r['busy']:4d} {load:>9} {r['budget_s']:9.2f} {r['wall_s']:8.1f} "
              f"{past:>7} {r['cpu_s']:7.1f} {r['sweeps']!s:>6} "
              f"{'yes' if r['max_error_cut'] else 'no':>4}")
    args.json.write_text(json.dumps({"quick": args.quick, "busy": args.busy,
                                     "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
