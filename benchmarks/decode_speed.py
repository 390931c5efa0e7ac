"""Decode speed (frames/s) of every codec, one frame at a time and in batches.

    .venv/bin/python benchmarks/decode_speed.py [--codecs pca,paper,ae,dynsurf] [--seconds 2]
        [--repeats 5] [--sweep]

Two meshes: a 13,718-vertex one (the full-resolution sample when it is cached in
benchmarks/results/cache/sample-full.dataset; otherwise codecs of that size fitted to random
frames / randomly initialised, which is fine for SPEED only: decoding cost does not depend
on the weights) and samba (9,971 vertices, codecs fitted briefly on the real capture).
Each figure: `--repeats` runs of `--seconds / --repeats` each, the best printed (the median
in brackets and in the JSON), then frames per CPU-second of the process (best run; what a
frame costs in CPU, all threads counted: steadier than wall time on shared cores).
Rows next to today's, same run: `dynsurf` decodes through the sparse skin (compiled kernels,
codec/skin/kernel.py; batches on two threads), `dynsurf-1thr` with batches on one thread,
`dynsurf-dense` the way it decoded before (the skin expanded into a dense `(d, 3N)` basis,
one GEMV / GEMM, BLAS threads as they come), each at the benchmark's latent cap (64) and at
`dynsurf train`'s default (128, `@default`);
`pca-1thr` is PCA with BLAS pinned to one thread. `--sweep` adds frames/s against batch size
(sparse kernels vs dense GEMM) for the default-latent codec on the first mesh.
Head to head (first, in the same run): the dynsurf decoder against numpy at its best on the
13,718-vertex mesh (K = 64 bones, J = 4, d = 69: the sample's skin sizes; random weights when
the sample is not cached, which does not change the work), a PCA-32 float32 GEMV for one
frame and a GEMM for a batch of `--batch`, BLAS with its default threads; the two sides
alternate round by round (`--repeats` rounds), the best of each kept, so load drifts hit
both. numpy at its best: the script re-executes itself without OPENBLAS_CORETYPE and
OPENBLAS_L2_SIZE (some machines set them, pinning OpenBLAS to an old kernel), for this
command only, and prints the kernel threadpoolctl reports. Then the first decode's latency
in a fresh interpreter, with an empty kernel cache and with the cache it left.
Writes benchmarks/results/decode_speed.json."""

from __future__ import annotations

import os
import sys

#: environment settings that pin OpenBLAS below the machine's best kernel
_BLAS_PINS = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")
if __name__ == "__main__" and any(k in os.environ for k in _BLAS_PINS):
    # before numpy loads OpenBLAS: this command only, the caller's environment is untouched
    _env = {k: v for k, v in os.environ.items() if k not in _BLAS_PINS}
    _env["DYNSURF_BENCH_UNPINNED"] = ",".join(k for k in _BLAS_PINS if k in os.environ)
    os.execve(sys.executable, [sys.executable, *sys.argv], _env)

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
RESULTS = ROOT / "benchmarks" / "results"
FULL_SAMPLE = RESULTS / "cache" / "sample-full.dataset"
LATENT = {"pca": 32, "paper": 128, "ae": 128, "dynsurf": 64}
#: `dynsurf train`'s default latent cap (the codec then picks d by its error target)
DEFAULT_LATENT = 128
SWEEP = (1, 2, 3, 4, 6, 8, 16, 32, 64, 256)


def frames_per_second(fn, seconds: float, per_call: int, repeats: int = 1,
                      cpu: list[float] | None = None) -> tuple[float, float]:
    """(best, median) frames/s over `repeats` runs of `seconds / repeats` each; appends to
    `cpu` the best frames per CPU-second of the whole process (all its threads: what a
    frame costs, less sensitive to other processes on shared cores than wall time)."""
    fn()  # warm up
    rates, cpu_rates = [], []
    for _ in range(repeats):
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while time.perf_counter() - t0 < seconds / repeats:
            fn()
            n += 1
        rates.append(n * per_call / (time.perf_counter() - t0))
        cpu_rates.append(n * per_call / max(time.process_time() - c0, 1e-9))
    if cpu is not None:
        cpu.append(max(cpu_rates))
    return max(rates), float(np.median(rates))


class DenseDecode:
    """dynsurf's decode before the compiled kernels: the skin expanded into a dense `(d, 3N)`
    float32 basis, `mean + z @ basis` (one GEMV a frame, one GEMM a batch)."""

    def __init__(self, codec):
        S = codec.decoder_structure()
        self.latent_dim, self.num_vertices = S.latent_dim, len(S.rest)
        self._mean = S.skin(S.x0).reshape(-1).astype(np.float32)  # skin is linear in bones
        self._dense = np.ascontiguousarray(
            np.stack([S.skin(b).reshape(-1) for b in S.basis]).astype(np.float32))
        self._nbytes = codec.nbytes()

    def decode(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, np.float32)
        if z.ndim == 1:
            return (z @ self._dense + self._mean).reshape(-1, 3)
        out = z @ self._dense
        out += self._mean
        return out.reshape(len(z), -1, 3)

    def nbytes(self) -> int:
        return self._nbytes


class Threaded:
    """The dynsurf codec with batches split over `threads` threads."""

    def __init__(self, codec, threads: int):
        self._codec, self._threads = codec, threads
        self.latent_dim, self.num_vertices = codec.latent_dim, codec.num_vertices

    def decode(self, z: np.ndarray) -> np.ndarray:
        dec = self._codec._decoder
        old, dec.threads = dec.threads, self._threads
        try:
            return self._codec.decode(z)
        finally:
            dec.threads = old

    def nbytes(self) -> int:
        return self._codec.nbytes()


def fitted_codec(name: str, frames: np.ndarray, faces: np.ndarray, device: str,
                 latent: int | None = None):
    """A codec of the given size fitted briefly (weights matter little for speed)."""
    from dynsurf.codec.base import FitConfig
    from dynsurf.codec.registry import get_codec_class

    cls = get_codec_class(name)
    latent = LATENT[name] if latent is None else latent
    cfg = FitConfig(latent_dim=min(latent, len(frames) - 1), epochs=1, seed=0,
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

        from dynsurf.codec.dense.network import DenseAutoencoder, DenseCodec
        from dynsurf.codec.registry import get_codec_class

        cls = get_codec_class(name)
        assert issubclass(cls, DenseCodec)
        torch.manual_seed(0)
        net = DenseAutoencoder(3 * num_vertices, LATENT[name], (300, 128), cls.variational)
        return cls(net, np.zeros(3 * num_vertices, np.float32), 1.0, {"dtype": "float32"})
    return None


def measure(codec, seconds: float, batch: int, repeats: int) -> dict:
    rng = np.random.default_rng(1)
    z = rng.normal(size=(batch, codec.latent_dim)).astype(np.float32)
    cpu: list[float] = []
    single, single_med = frames_per_second(lambda: codec.decode(z[0]), seconds, 1, repeats,
                                           cpu)
    batched, batched_med = frames_per_second(lambda: codec.decode(z), seconds, batch, repeats,
                                             cpu)
    return {"single_fps": single, "single_fps_median": single_med, "batched_fps": batched,
            "batched_fps_median": batched_med, "single_fps_per_cpu_s": cpu[0],
            "batched_fps_per_cpu_s": cpu[1], "batch": batch, "repeats": repeats,
            "decoder_bytes": codec.nbytes(), "latent_dim": codec.latent_dim,
            "vertices": codec.num_vertices, "load_average": os.getloadavg()[0]}


def variants(name: str, codec, frames, faces, device: str):
    """(row name, decoder) pairs measured for one fitted codec, in this order."""
    if name == "pca":
        from threadpoolctl import threadpool_limits

        class Pinned:
            latent_dim, num_vertices = codec.latent_dim, codec.num_vertices
            nbytes = codec.nbytes

            def decode(self, z):
                with threadpool_limits(1):
                    return codec.decode(z)

        return [("pca", codec), ("pca-1thr", Pinned())]
    if name != "dynsurf":
        return [(name, codec)]
    out = []
    for tag, c in (("", codec), ("@default", fitted_codec(name, frames, faces, device,
                                                          DEFAULT_LATENT))):
        if frames is None:
            break
        out += [(f"dynsurf{tag}", c), (f"dynsurf-1thr{tag}", Threaded(c, 1)),
                (f"dynsurf-dense{tag}", DenseDecode(c))]
    return out


def sweep(codec, seconds: float, repeats: int) -> list[dict]:
    """frames/s against batch size: the compiled sparse path (2 and 1 threads) and dense."""
    rng = np.random.default_rng(2)
    rows = []
    for how, dec in (("sparse", codec), ("sparse-1thr", Threaded(codec, 1)),
                     ("dense", DenseDecode(codec))):
        for T in SWEEP:
            z = rng.normal(size=(T, codec.latent_dim)).astype(np.float32)
            cpu: list[float] = []
            best, med = frames_per_second(lambda dec=dec, z=z: dec.decode(z), seconds, T,
                                          repeats, cpu)
            rows.append({"path": how, "batch": T, "fps": best, "fps_median": med,
                         "fps_per_cpu_s": cpu[0],
                         "latent_dim": codec.latent_dim, "load_average": os.getloadavg()[0]})
            print(f"  sweep {how:<12} batch {T:>4}  {best:>9.0f} fps ({med:.0f})  per CPU-s "
                  f"{cpu[0]:.0f}", flush=True)
    return rows


def blas_info() -> list[dict]:
    """What threadpoolctl reports of the BLAS numpy uses (kernel architecture, threads)."""
    from threadpoolctl import threadpool_info

    return [{k: i.get(k) for k in ("internal_api", "version", "architecture", "num_threads",
                                   "threading_layer")}
            for i in threadpool_info() if i.get("user_api") == "blas"]


def synthetic_dynsurf(num_vertices: int, bones: int, latent: int, weights: int = 4):
    """A dynsurf codec of the given sizes with a random valid skin (distinct bones per vertex,
    weights in 1/255 steps): decode cost depends on the sizes only."""
    from dynsurf.codec.skin.codec import DynsurfCodec
    from dynsurf.codec.skin.linear import StoredSkin, quantise_weights

    rng = np.random.default_rng(0)
    n, K, J = num_vertices, bones, weights
    index = np.argsort(rng.random((n, K)), axis=1)[:, :J]
    w = rng.random((n, J)) + 0.05
    wq = quantise_weights(w / w.sum(axis=1, keepdims=True))
    stored = StoredSkin(rng.integers(0, 65536, size=(n, 3), dtype=np.uint16),
                        np.full(3, -1.0, np.float32), np.full(3, 2.0 / 65535, np.float32),
                        index.astype(np.uint8), wq[:, :-1].copy())
    eye = np.concatenate([np.eye(3), np.zeros((3, 1))], axis=1)
    x0 = (eye[None] + 0.1 * rng.normal(size=(K, 3, 4))).transpose(0, 2, 1).reshape(4 * K, 3)
    basis = 0.05 * rng.normal(size=(latent, 4 * K, 3))
    return DynsurfCodec(stored, K, x0.astype(np.float32), basis.astype(np.float16))


#: a fresh interpreter's first decode: import, kernels (compiled or loaded), one frame
_FIRST_CALL = """
import sys, time
sys.path.insert(0, sys.argv[1])
t = time.perf_counter()
import numpy as np
from dynsurf.codec.skin.kernel import SkinDecoder
d = SkinDecoder(np.zeros((64, 3), np.float32), np.zeros((64, 4), np.int64),
                np.full((64, 4), 0.25, np.float32), np.zeros((8, 3, 4), np.float32),
                np.zeros((5, 8, 3, 4), np.float32))
d.decode(np.zeros(5, np.float32)); d.decode(np.zeros((40, 5), np.float32))
print(time.perf_counter() - t)
"""


def first_call_seconds() -> dict:
    """Seconds from a fresh interpreter's first import to its first decoded frame and
    batch: with an empty numba cache (the kernels compiled: a fresh install's first
    decode) and then with that cache (loaded)."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp)

        def run() -> float:
            return float(subprocess.run([sys.executable, "-c", _FIRST_CALL, str(ROOT / "src")],
                                        env=env, check=True, capture_output=True,
                                        text=True).stdout.split()[-1])

        cold = run()
        return {"cold_s": cold, "cached_s": min(run() for _ in range(3))}


def head_to_head(codec, seconds: float, batch: int, repeats: int) -> dict:
    """The dynsurf decode against a PCA-32 float32 GEMV (one frame) and GEMM (`batch`
    frames) on the same vertex count, numpy/BLAS as they come; rounds alternate the sides,
    the best of each kept (frames/s)."""
    rng = np.random.default_rng(3)
    N = codec.num_vertices
    B = rng.normal(size=(32, 3 * N)).astype(np.float32)
    mean = rng.normal(size=3 * N).astype(np.float32)
    zp = rng.normal(size=(batch, 32)).astype(np.float32)
    zd = rng.normal(size=(batch, codec.latent_dim)).astype(np.float32)

    def gemv() -> np.ndarray:
        return (zp[0] @ B + mean).reshape(N, 3)

    def gemm() -> np.ndarray:
        out = zp @ B
        out += mean
        return out.reshape(batch, N, 3)

    from threadpoolctl import threadpool_limits

    one = Threaded(codec, 1)

    cases = {"dynsurf_single": (lambda: codec.decode(zd[0]), 1),
             "pca32_gemv_single": (gemv, 1),
             f"dynsurf_batch{batch}": (lambda: codec.decode(zd), batch),
             f"pca32_gemm_batch{batch}": (gemm, batch),
             "dynsurf_single_1thr": (lambda: one.decode(zd[0]), 1),
             "pca32_gemv_single_1thr": (gemv, 1)}
    best = {k: 0.0 for k in cases}
    per_cpu = {k: 0.0 for k in cases if k.endswith("_1thr")}
    for _ in range(repeats):
        for k, (fn, per) in cases.items():
            if k not in per_cpu:
                best[k] = max(best[k], frames_per_second(fn, seconds / repeats, per)[0])
                continue
            with threadpool_limits(1):  # BLAS on one thread (set once: the call is slow)
                best[k] = max(best[k], frames_per_second(fn, seconds / repeats, per)[0])
                # frames per CPU-second of the calling thread
                n, c0 = 0, time.thread_time()
                t0 = time.perf_counter()
                while time.perf_counter() - t0 < seconds / repeats:
                    fn()
                    n += 1
                per_cpu[k] = max(per_cpu[k], n * per / max(time.thread_time() - c0, 1e-9))
    out: dict = {"vertices": N, "bones": codec.num_bones, "latent_dim": codec.latent_dim,
                 "batch": batch, "rounds": repeats, "fps": best,
                 "fps_per_thread_cpu_s": per_cpu,
                 "single_1thr_vs_gemv_1thr": best["dynsurf_single_1thr"] / best[
                     "pca32_gemv_single_1thr"],
                 "single_vs_gemv": best["dynsurf_single"] / best["pca32_gemv_single"],
                 "batch_vs_gemm": best[f"dynsurf_batch{batch}"] / best[
                     f"pca32_gemm_batch{batch}"],
                 "load_average": os.getloadavg()[0],
                 "first_call": first_call_seconds()}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--codecs", default="pca,paper,ae,dynsurf")
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=5,
                    help="runs per figure (each --seconds/--repeats long): best and median")
    ap.add_argument("--sweep", action="store_true",
                    help="also frames/s against batch size for the default-latent dynsurf")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--only-head-to-head", action="store_true",
                    help="stop after the head-to-head figures")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1: a player decodes on one thread; more threads "
                    "slow single-frame decode down on a busy machine)")
    a = ap.parse_args()
    sys.path.insert(0, str(ROOT / "src"))
    import torch

    torch.set_num_threads(a.threads)

    from dynsurf.codec.registry import CodecUnavailableError

    blas = blas_info()
    unpinned = os.environ.get("DYNSURF_BENCH_UNPINNED")
    print(f"BLAS: {blas}" + (f" (re-executed without {unpinned})" if unpinned else ""),
          flush=True)
    h2h = head_to_head(synthetic_dynsurf(13718, 64, 69), 2 * a.seconds, a.batch,
                       max(a.repeats, 5))
    f = h2h["fps"]
    print(f"head to head, 13718 vertices, K=64, d=69 (load {h2h['load_average']:.1f}): "
          f"single {f['dynsurf_single']:.0f} vs PCA-32 GEMV {f['pca32_gemv_single']:.0f} fps "
          f"= {h2h['single_vs_gemv']:.2f}x; batch {a.batch} {f[f'dynsurf_batch{a.batch}']:.0f} "
          f"vs GEMM {f[f'pca32_gemm_batch{a.batch}']:.0f} fps = {h2h['batch_vs_gemm']:.2f}x; "
          f"one thread each: single {f['dynsurf_single_1thr']:.0f} vs GEMV "
          f"{f['pca32_gemv_single_1thr']:.0f} = {h2h['single_1thr_vs_gemv_1thr']:.2f}x",
          flush=True)
    fc = h2h["first_call"]
    print(f"  first decode in a fresh interpreter: {fc['cold_s']:.2f} s with an empty kernel "
          f"cache (compiled), {fc['cached_s']:.2f} s from the cache", flush=True)
    c = h2h["fps_per_thread_cpu_s"]
    print("  one thread, frames per CPU-second of that thread (steadier under load): " + ", ".join(
        f"{k} {v:.0f}" for k, v in c.items()), flush=True)
    rows, notes = [], []
    sweeps: list[dict] = []
    if a.only_head_to_head:
        RESULTS.mkdir(parents=True, exist_ok=True)
        out = RESULTS / "decode_speed_head_to_head.json"
        out.write_text(json.dumps({"benchmark": "decode_speed", "blas": blas,
                                   "blas_unpinned": unpinned, "head_to_head": h2h,
                                   "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())},
                                  indent=2))
        print(f"wrote {out}")
        return
    meshes: list[tuple[str, np.ndarray | None, np.ndarray | None, str]] = []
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
                    assert faces is not None
                    codec = fitted_codec(name, frames, faces, a.device)
            except CodecUnavailableError as e:
                notes.append(f"{mesh}/{name}: {e}")
                continue
            if hasattr(codec, "to"):
                codec.to(a.device)
            for row, dec in variants(name, codec, frames, faces, a.device):
                r = {"mesh": mesh, "codec": row, "weights": how,
                     **measure(dec, a.seconds, a.batch, a.repeats)}
                rows.append(r)
                print(f"{mesh:<14}{row:<22}{r['vertices']:>7} verts  d={r['latent_dim']:<4}"
                      f"single {r['single_fps']:>8.0f} ({r['single_fps_median']:>6.0f}) fps  "
                      f"batch {a.batch} {r['batched_fps']:>8.0f} "
                      f"({r['batched_fps_median']:>6.0f}) fps   per CPU-s "
                      f"{r['single_fps_per_cpu_s']:>7.0f} / {r['batched_fps_per_cpu_s']:>7.0f}  "
                      f"decoder {r['decoder_bytes'] / 1e6:.2f} MB   load {r['load_average']:.1f}",
                      flush=True)
                if a.sweep and row == "dynsurf@default" and not sweeps:
                    sweeps = sweep(dec, a.seconds, a.repeats)
    for n in notes:
        print("note:", n)
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / "decode_speed.json"
    out.write_text(json.dumps({
        "benchmark": "decode_speed", "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "device": a.device, "torch_threads": torch.get_num_threads(),
        "load_average": os.getloadavg(), "notes": notes, "blas": blas,
        "blas_unpinned": unpinned, "head_to_head": h2h,
        "rows": rows, "batch_sweep": sweeps}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
