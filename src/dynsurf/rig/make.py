"""`make_rig`: the rig stage as one library call, from a model directory to a rig directory
(`dynsurf rig`). It owns the stage's policy: the model is identified and the output checked
before anything is fitted, the skeleton is fitted from the geometry or taken from the
dataset the model records (`skeleton="true"`), the fit's seconds are recorded, and the rig
is written atomically (rig/store.py)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from dynsurf.atomic import prepare_output
from dynsurf.data.dataset import Dataset
from dynsurf.errors import InputError
from dynsurf.identity import identify
from dynsurf.model.store import load_model
from dynsurf.rig.build import ProgressFn, fit_rig, true_skeleton_rig
from dynsurf.rig.fit import MAX_JOINTS
from dynsurf.rig.labels import read_joint_map
from dynsurf.rig.store import KIND, describe_rig, save_rig

__all__ = ["RigParams", "RigResult", "make_rig"]

SKELETONS = ("fitted", "true")


@dataclass(frozen=True)
class RigParams:
    """How the rig is fitted (docs/rig.md): at most `joints` joints (None: chosen by error),
    a joint map file (JSON, joint name -> humanoid label), the corrective's shapes, the
    skeleton's source (`fitted` from the geometry, or the `true` one the model's dataset
    carries, `dataset` overriding the recorded path), the seed."""

    joints: int | None = None
    joint_map: Path | None = None
    components: int = 32
    corrective: bool = True
    skeleton: str = "fitted"
    dataset: Path | None = None
    seed: int = 0

    def check(self) -> None:
        """One InputError for the first setting that does not go together."""
        if self.skeleton not in SKELETONS:
            raise InputError(f"--skeleton must be fitted or true, got {self.skeleton!r}")
        if self.dataset is not None and self.skeleton != "true":
            raise InputError("--dataset goes with --skeleton true")
        if self.joints is not None and not 1 <= self.joints <= MAX_JOINTS:
            raise InputError(f"--joints must be 1 to {MAX_JOINTS}, got {self.joints}")


@dataclass(frozen=True)
class RigResult:
    """What `make_rig` wrote, as `dynsurf rig` prints it: joints (and how many carry a
    humanoid label), motions, the corrective (None: skinning alone scored best), and the
    fit figures in percent of the bounding-box diagonal, with its wall seconds."""

    path: Path
    joints: int
    humanoid_labels: int
    motions: int
    corrective_kind: str | None
    corrective_components: int
    skinning_mean_pct: float
    pose_surface_mean_pct: float | None
    seconds: float


def make_rig(model: str | Path, out: str | Path, params: RigParams | None = None, *,
             overwrite: bool = False, progress: ProgressFn | None = None) -> RigResult:
    """Fit the rig of the model directory `model` and write it to `out` (see `RigParams`);
    `progress(stage, done, total)` hears the fit's stages."""
    model, out = Path(model), Path(out)
    params = params or RigParams()
    identify(model, ("model",), hint="`dynsurf rig` fits a trained model (`dynsurf train`)")
    prepare_output(out, overwrite=overwrite, kind=KIND)
    mapping = read_joint_map(params.joint_map) if params.joint_map is not None else None
    params.check()
    m = load_model(model)
    ds = None
    if params.skeleton == "true":
        recorded = (m.meta.get("dataset") or {}).get("path")
        where = (params.dataset if params.dataset is not None
                 else Path(recorded) if recorded else None)
        if where is None:
            raise InputError("--skeleton true needs the model's dataset: give --dataset",
                             path=model)
        identify(where, ("dataset",))
        ds = Dataset.open(where)
    t0 = time.perf_counter()
    if ds is not None:
        rig = true_skeleton_rig(m, ds, joint_map=mapping, corrective=params.corrective,
                                components=params.components, progress=progress)
    else:
        rig = fit_rig(m, joints=params.joints, joint_map=mapping, seed=params.seed,
                      corrective=params.corrective, components=params.components,
                      progress=progress)
    rig.meta.setdefault("figures", {})["seconds"] = round(time.perf_counter() - t0, 3)
    path = save_rig(rig, out, overwrite=overwrite)
    d = describe_rig(path)
    f, cor = d["figures"], d["corrective"]
    ps = f.get("pose_surface_mean_pct")
    return RigResult(
        path, int(d["joints"]), int(d["humanoid_labels"]), len(d["motions"]),
        None if cor is None else str(cor["kind"]), 0 if cor is None else int(cor["components"]),
        float(f["skinning_mean_pct"]), None if ps is None else float(ps), float(f["seconds"]),
    )
