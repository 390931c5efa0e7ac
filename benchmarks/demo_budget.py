"""Does `dynsurf demo` keep its budgets (docs/demo.md, "The model stage's budget")? Two parts,
each with no extra load and again beside `--busy` busy-loop processes (a `stress`-like load:
each spins on a core until the run ends):

1. the first run, as a new user gets it: a fresh interpreter (imports included) runs the
   whole demo into an empty folder up to the point where the viewer would start; per stage
   its wall and CPU seconds against its budget (the model stage's `--minutes`; "ready"
   against the 60 s goal on a quiet 2-core machine), from `demo.json` and the child's wall;
2. the model stage alone (`train_in_budget`) with a budget that ends at once: the setup
   before the first sweep and the remainder the deadline cannot cut (the bone PCA, the
   round-trip errors, encoding, writing).

Prints one table and writes JSON. Timing: run it on a quiet machine.

    python benchmarks/demo_budget.py [--quick] [--busy 4] [--no-remainder] [--out DIR]
                                     [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

#: the goal of issue 16: the viewer ready within this many seconds of the command, on a quiet
#: 2-core machine after install
READY_GOAL_S = 60.0

_FIRST_RUN = textwrap.dedent("""
    import json, sys, time
    from pathlib import Path
    from dynsurf.demo import DemoConfig, run_demo
    result = run_demo(DemoConfig(out=Path(sys.argv[1]), quick=sys.argv[2] == "1"))
    print(json.dumps({n: {"status": r.status, "wall_s": r.seconds, "cpu_s": r.cpu_seconds,
                          "budget_s": r.budget_s, "over_budget": r.over_budget}
                      for n, r in result.stages.items()}))
""")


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


def first_run(out: Path, quick: bool) -> tuple[float, dict[str, dict[str, Any]]]:
    """The demo's first run in a fresh interpreter: (wall seconds to ready, per stage)."""
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", _FIRST_RUN, str(out), "1" if quick else "0"],
                          capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"the demo failed:\n{done.stderr}")
    return wall, json.loads(done.stdout.strip().splitlines()[-1])


def remainder(out: Path, quick: bool) -> dict[str, Any]:
    """The model stage with a budget that ends at once (the dataset built first, untimed)."""
    from dynsurf.data.sample.generate import build_sample
    from dynsurf.demo import DemoConfig, Reporter, train_in_budget
    from dynsurf.model.store import read_model_json

    c = DemoConfig(out=out, quick=quick, minutes=0.01 / 60).resolved()
    data = out / "dataset"
    if not (data / "dataset.json").is_file():
        build_sample(data, clips=str(c.clips), resolution=c.resolution, seed=c.seed,
                     overwrite=True)
    wall, cpu = time.perf_counter(), time.process_time()
    train_in_budget(data, out / "model", c, Reporter())
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    t = read_model_json(out / "model")["training"]
    return {"wall_s": wall, "cpu_s": cpu, "budget_s": 60.0 * float(c.minutes or 0),
            "sweeps": t.get("sweeps"), "max_error_cut": bool(t.get("max_error_cut")),
            "refit_cut": bool(t.get("refit_cut"))}


def _past(wall: float, budget: float | None) -> str:
    return "-" if not budget or budget < 1 else f"{100.0 * (wall - budget) / budget:+.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the --quick demo")
    ap.add_argument("--busy", type=int, default=4,
                    help="busy-loop processes of the loaded runs (0: the quiet runs only)")
    ap.add_argument("--no-remainder", action="store_true",
                    help="skip part 2 (the model stage with a budget that ends at once)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/dynsurf-demo-budget"))
    ap.add_argument("--json", type=Path, default=Path("benchmarks/demo_budget.json"))
    args = ap.parse_args()

    rows: list[dict[str, Any]] = []
    for busy in sorted({0, max(0, args.busy)}):
        with busy_loops(busy):
            load0 = os.getloadavg()[0]
            ready, stages = first_run(args.out / "first", args.quick)
            load = [load0, os.getloadavg()[0]]
            for name, s in stages.items():
                rows.append({"part": "first run", "stage": name, "busy": busy, "load": load,
                             **s})
            goal = READY_GOAL_S if not args.quick else None
            rows.append({"part": "first run", "stage": "ready", "busy": busy, "load": load,
                         "wall_s": ready, "cpu_s": None, "budget_s": goal})
            if not args.no_remainder:
                load0 = os.getloadavg()[0]
                r = remainder(args.out / "remainder", args.quick)
                rows.append({"part": "budget ends at once", "stage": "model", "busy": busy,
                             "load": [load0, os.getloadavg()[0]], **r})
    print(f"demo {'--quick' if args.quick else 'full'}, {os.cpu_count()} cores; budget: the "
          f"model stage's --minutes, ready: the {READY_GOAL_S:g} s goal (full demo)",
          file=sys.stderr)
    print(f"{'part':20} {'stage':10} {'busy':>4} {'load':>6} {'budget s':>8} {'wall s':>7} "
          f"{'past %':>7} {'CPU s':>6}")
    for r in rows:
        span = "{:.0f}-{:.0f}".format(*r["load"])
        budget, wall = r.get("budget_s"), float(r["wall_s"])
        cpu = "-" if r.get("cpu_s") is None else f"{float(r['cpu_s']):.1f}"
        shown = "-" if budget is None else f"{float(budget):.1f}"
        print(f"{r['part']:20} {r['stage']:10} {r['busy']:4d} {span:>6} {shown:>8} "
              f"{wall:7.1f} {_past(wall, budget):>7} {cpu:>6}")
    args.json.write_text(json.dumps({"quick": args.quick, "busy": args.busy, "rows": rows},
                                    indent=1))


if __name__ == "__main__":
    main()
