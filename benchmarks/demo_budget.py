"""What the demo's model stage costs past its budget's end (docs/demo.md, "The model stage's
budget"): the demo's dataset (full or `--quick`) trained by `train_in_budget` with budgets
that end at once (only the setup before the first sweep, then the remainder the deadline
cannot cut: the bone PCA, the round-trip errors, encoding, writing) and with the demo's own
budget. Prints a table (wall and CPU seconds of the stage) and writes JSON.

    python benchmarks/demo_budget.py [--quick] [--out DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the --quick demo's dataset")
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
    for label, minutes in (("budget 0.01 s (ends at once)", 0.01 / 60),
                           (f"demo budget {60 * float(base.minutes or 0):g} s", base.minutes)):
        c = DemoConfig(out=args.out, quick=args.quick, minutes=minutes).resolved()
        wall, cpu = time.perf_counter(), time.process_time()
        train_in_budget(data, args.out / "model", c, Reporter())
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        t = read_model_json(args.out / "model")["training"]
        rows.append({"run": label, "budget_s": 60.0 * float(minutes or 0), "wall_s": wall,
                     "cpu_s": cpu, "sweeps": t.get("sweeps"), "stopped": t.get("stopped"),
                     "max_error_cut": bool(t.get("max_error_cut"))})
    load = os.getloadavg()[0]
    print(f"demo dataset {'quick' if args.quick else 'full'}, load average {load:.1f}, "
          f"{os.cpu_count()} cores", file=sys.stderr)
    print(f"{'run':32} {'budget s':>9} {'wall s':>8} {'CPU s':>7} {'sweeps':>6} {'cut':>4}")
    for r in rows:
        print(f"{r['run']:32} {r['budget_s']:9.2f} {r['wall_s']:8.1f} {r['cpu_s']:7.1f} "
              f"{r['sweeps']!s:>6} {'yes' if r['max_error_cut'] else 'no':>4}")
    args.json.write_text(json.dumps({"quick": args.quick, "load_average": load,
                                     "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
