"""Peak memory of every stage, measured, against the formulas of docs/memory.md.

    .venv/bin/python benchmarks/memory_stages.py [--bodies 1,3] [--codecs pca,dynsurf,paper,ae]

Each stage runs as the CLI (or, for play, the Player API) in its own process; its peak
resident set (ru_maxrss of that process, from `os.wait4`) is read when it ends. Every stage
runs on the low-resolution sample (`dynsurf sample --resolution low`, N = 1,229 vertices) with
1 and 3 bodies (1,007 and 3,021 frames): the difference between the two sizes isolates the
part that grows with the data, which is compared to the formula's data term; the rest (the
interpreter and its libraries, R0) is reported as the intercept. Peaks are GNU time's
maximum resident set of the command (see `measure`). Import reads the whole
sample as ONE motion (an .npz of all its frames), so its data term is its longest motion.

Prints a table, writes benchmarks/results/memory_stages.json."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
CACHE = RESULTS / "cache"
MB = 2**20
LATENT = 16
SIM_VERTICES = 256
PLAY_STEPS = 600
TIME = "/usr/bin/time"

PLAY = """
import sys
from dynsurf.bundle import load_character
from dynsurf.synth.player import Player
p = Player(load_character(sys.argv[1]))
for _ in range(int(sys.argv[2])):
    p.step()
"""


def say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def sample(bodies: int) -> Path:
    from dynsurf.data.sample.generate import build_sample

    path = CACHE / f"memory-low-all-{bodies}bodies.dataset"
    if not path.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        say(f"building the sample with {bodies} bodies")
        build_sample(path, clips="all", resolution="low", bodies=bodies, seed=0)
    return path


def one_motion_npz(dataset: Path, out: Path) -> int:
    """All frames of `dataset` (root re-applied) as one motion in `out`; its frame count."""
    from dynsurf.data.dataset import Dataset
    from dynsurf.data.formats.npz import write_npz

    ds = Dataset.open(dataset)
    v = np.concatenate([m.captured() for m in ds])
    write_npz(out, v, ds.faces, fps=ds.fps)
    return int(len(v))


def measure(cmd: Sequence[str]) -> tuple[float, float]:
    """(peak RSS in MiB, wall seconds) of `cmd` run to the end in its own process.

    Through /usr/bin/time (GNU time, `%M`: the command's maximum resident set in KiB): Linux
    carries a process's high-water RSS over fork and exec, so a command forked straight from
    this (large) process would report at least this process's RSS."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    with tempfile.NamedTemporaryFile("r", suffix=".rss") as f:
        t = time.perf_counter()
        p = subprocess.run([TIME, "-f", "%M", "-o", f.name, *cmd], env=env,
                           stdout=subprocess.DEVNULL)
        if p.returncode != 0:
            raise SystemExit(f"failed (exit {p.returncode}): {' '.join(cmd)}")
        return int(f.read().split()[-1]) / 1024, time.perf_counter() - t


def dynsurf(*args: str) -> list[str]:
    return [sys.executable, "-c", "from dynsurf.cli import main; main()", *args, "--quiet"]


def run_size(bodies: int, codecs: Sequence[str], tmp: Path) -> dict[str, Any]:
    """Every stage on the sample with `bodies` bodies: {stage: {rss_mb, seconds}} and sizes."""
    from dynsurf.data.dataset import Dataset

    ds_path = sample(bodies)
    ds = Dataset.open(ds_path)
    d = tmp / f"b{bodies}"
    d.mkdir()
    sizes: dict[str, Any] = {"bodies": bodies, "T": ds.total_frames, "N": ds.num_vertices,
                             "motions": len(ds), "T_max": max(s.frames for s in ds.meta.motions)}
    npz = d / "all.npz"
    sizes["T_import"] = one_motion_npz(ds_path, npz)
    out: dict[str, Any] = {"sizes": sizes}

    def stage(name: str, cmd: list[str]) -> None:
        say(f"  {name} ({bodies} bodies) ...")
        rss, s = measure(cmd)
        out[name] = {"rss_mb": rss, "seconds": s}
        say(f"    {rss:.0f} MB, {s:.1f} s")

    stage("import", dynsurf("import", str(npz), "-o", str(d / "imported")))
    for codec in codecs:
        budget = ["--epochs", "2"] if codec in ("paper", "ae") else []
        stage(f"train_{codec}", dynsurf("train", str(ds_path), "-o", str(d / f"m_{codec}"),
                                        "--codec", codec, "--latent", str(LATENT), *budget))
    model = d / f"m_{codecs[0]}"
    stage("graph", dynsurf("graph", str(ds_path), "-o", str(d / "graph"), "--vertices",
                           str(SIM_VERTICES)))
    sizes["E"] = json.loads((d / "graph" / "graph.json").read_text())["edges_after"]["total"]
    sizes["T_train"] = sum(len(m) for m in load_model_split(model).values())
    stage("eval", dynsurf("eval", str(model), str(ds_path), "--json", str(d / "eval.json")))
    stage("bundle", dynsurf("bundle", str(model), str(d / "graph"), "-o", str(d / "char")))
    stage("play", [sys.executable, "-c", PLAY, str(d / "char"), str(PLAY_STEPS)])
    return out


def load_model_split(model: Path) -> dict[str, list[int]]:
    """Training frame indices of each motion of `model` (all but its validation frames)."""
    from dynsurf.model.store import load_model

    m = load_model(model)
    val = m.split.get("validation", {})
    return {n: [t for t in range(len(z)) if t not in set(val.get(n, []))]
            for n, z in m.latents.items() if n not in m.split.get("holdout", [])}


# data term of each stage's formula (docs/memory.md), bytes, from the sizes of one run
def _graph_term(s: dict[str, Any]) -> float:
    """The in-memory build's peak over its stages: similarity (features, the padded matrix
    and its trimmed copy), candidates (S, M, the minimum filter, masks), DTW (S, padded S,
    one chunk of cost cubes)."""
    F = s["T"]
    return max(24.0 * F * SIM_VERTICES + 8.0 * F * F, 14.0 * F * F,
               8.0 * F * F + DTW_CHUNK_BYTES)


def _tables_term(s: dict[str, Any]) -> float:
    return 700.0 * s["E"] + 52.0 * s["T"] * s["motions"] + 4.0 * LATENT * s["T"]


def _pca_term(s: dict[str, Any]) -> float:
    n, t, tr = s["N"], s["T"], s["T_train"]
    return 12.0 * n * t + 36.0 * n * tr + 32.0 * tr * tr


#: the DTW's cost cubes of one chunk: 2,048 pairs x (b_max + 1)^2 cells x ~14 bytes
#: (b_max = 60 frames: 2 s at 30 fps)
DTW_CHUNK_BYTES = 14.0 * 2048 * 61**2

FORMULAS: dict[str, tuple[str, Callable[[dict[str, Any]], float]]] = {
    "import": ("12 N T_m", lambda s: 12.0 * s["N"] * s["T_import"]),
    "train_pca": ("12 N T + 36 N T_tr + 32 T_tr^2", _pca_term),
    "train_dynsurf": ("24 N T + codec (fixed)", lambda s: 24.0 * s["N"] * s["T"]),
    "train_paper": ("24 N T + codec (fixed)", lambda s: 24.0 * s["N"] * s["T"]),
    "train_ae": ("24 N T + codec (fixed)", lambda s: 24.0 * s["N"] * s["T"]),
    "graph": ("max(24 F K + 8 F^2, 14 F^2, 8 F^2 + DTW chunk)", _graph_term),
    "eval": ("no N T term (blocks)", lambda s: 0.0),
    "bundle": ("700 E + 52 F M + 4 d T", _tables_term),
    "play": ("700 E + 52 F M + 4 d T", _tables_term),
}


def table(runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Print and return each stage's measured growth from the first to the last run against
    its formula's, and the intercept R0 (measured minus the formula's data term)."""
    lo, hi = runs[0], runs[-1]
    rows = []
    print(f"\npeak RSS per stage (low-res sample, N = {lo['sizes']['N']}; T = "
          f"{lo['sizes']['T']} and {hi['sizes']['T']} frames; {os.cpu_count()} cores)")
    print(f"{'stage':15s} {'MB small':>9s} {'MB large':>9s} {'growth MB':>10s} "
          f"{'formula MB':>11s} {'R0 MB':>7s}  formula")
    for name, (text, term) in FORMULAS.items():
        if name not in lo or name not in hi:
            continue
        grow = hi[name]["rss_mb"] - lo[name]["rss_mb"]
        want = (term(hi["sizes"]) - term(lo["sizes"])) / MB
        r0 = lo[name]["rss_mb"] - term(lo["sizes"]) / MB
        rows.append({"stage": name, "formula": text, "rss_mb": [r[name]["rss_mb"] for r in runs],
                     "seconds": [r[name]["seconds"] for r in runs], "growth_mb": grow,
                     "formula_growth_mb": want, "r0_mb": r0})
        print(f"{name:15s} {lo[name]['rss_mb']:9.0f} {hi[name]['rss_mb']:9.0f} {grow:10.0f} "
              f"{want:11.0f} {r0:7.0f}  {text}")
    return rows


def runs_of(saved: dict[str, Any]) -> list[dict[str, Any]]:
    """The runs of a saved result (its rows regrouped per size)."""
    runs: list[dict[str, Any]] = [{"sizes": s} for s in saved["sizes"]]
    for row in saved["rows"]:
        for i, run in enumerate(runs):
            run[row["stage"]] = {"rss_mb": row["rss_mb"][i], "seconds": row["seconds"][i]}
    return runs


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bodies", default="1,3", help="two sample sizes (bodies)")
    ap.add_argument("--codecs", default="pca,dynsurf,paper,ae")
    ap.add_argument("--out", type=Path, default=RESULTS / "memory_stages.json")
    ap.add_argument("--table", type=Path, help="only tabulate this saved result again")
    a = ap.parse_args(argv)
    if a.table:
        saved = json.loads(a.table.read_text())
        runs = runs_of(saved)
    else:
        codecs = [c for c in a.codecs.split(",") if c]
        tmp = Path(tempfile.mkdtemp(prefix="memory_stages."))
        runs = [run_size(int(b), codecs, tmp) for b in a.bodies.split(",")]
    rows = table(runs)
    out = {"sizes": [r["sizes"] for r in runs], "latent": LATENT,
           "similarity_vertices": SIM_VERTICES, "cores": os.cpu_count(), "rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1))
    say(f"wrote {a.out}")
    return out


if __name__ == "__main__":
    main()
