"""`dynsurf rig MODEL -o RIG`: fit the character's skeleton, skin, poses and corrective from
its captured motions (docs/rig.md)."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from dynsurf.commands._options import check_number
from dynsurf.progress import bars, info, quiet_option


def register(app: typer.Typer) -> None:
    @app.command("rig")
    def rig(
        model: Path = typer.Argument(..., help="Model directory (from `dynsurf train`)."),
        output: Path = typer.Option(..., "-o", "--output", help="Rig directory to write."),
        joints: int = typer.Option(
            None, "--joints", help="At most this many joints (default: chosen by error)."),
        joint_map: Path = typer.Option(
            None, "--map", help="JSON object joint name -> humanoid label, overriding the "
            "labels found from the tree's shape."),
        components: int = typer.Option(
            32, "--components", help="Corrective shapes at most (glTF morph targets; 1..64)."),
        no_corrective: bool = typer.Option(
            False, "--no-corrective", help="Skinning alone: fit no pose-space corrective."),
        skeleton: str = typer.Option(
            "fitted", "--skeleton", help="fitted (from the geometry, any creature) or true "
            "(the skeleton the dataset carries: the one-body built-in sample's DeepMimic "
            "humanoid)."),
        dataset: Path = typer.Option(
            None, "--dataset", help="With --skeleton true: the model's dataset (default: the "
            "one the model records)."),
        seed: int = typer.Option(0, "--seed", help="Seed of the fit."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing rig."),
        quiet: bool = quiet_option(),
    ) -> None:
        """Fit a skeleton (joints, hierarchy, skin, per-frame poses) and a pose-to-surface
        corrective to a model's captured motions."""
        from dynsurf.atomic import prepare_output
        from dynsurf.data.dataset import Dataset
        from dynsurf.errors import InputError
        from dynsurf.identity import identify
        from dynsurf.model.store import load_model
        from dynsurf.rig.build import fit_rig, true_skeleton_rig
        from dynsurf.rig.labels import read_joint_map
        from dynsurf.rig.store import KIND, describe_rig, save_rig

        check_number("--joints", joints, low=1)
        check_number("--components", components, low=1, high=64)
        identify(model, ("model",), hint="`dynsurf rig` fits a trained model (`dynsurf train`)")
        prepare_output(output, overwrite=overwrite, kind=KIND)
        mapping = read_joint_map(joint_map) if joint_map is not None else None
        if skeleton not in ("fitted", "true"):
            raise InputError(f"--skeleton must be fitted or true, got {skeleton!r}")
        if dataset is not None and skeleton != "true":
            raise InputError("--dataset goes with --skeleton true")
        m = load_model(model)
        ds = None
        if skeleton == "true":
            recorded = (m.meta.get("dataset") or {}).get("path")
            where = dataset if dataset is not None else Path(recorded) if recorded else None
            if where is None:
                raise InputError("--skeleton true needs the model's dataset: give --dataset",
                                 path=model)
            identify(where, ("dataset",))
            ds = Dataset.open(where)
        t0 = time.perf_counter()
        with bars() as b:
            if ds is not None:
                rig_ = true_skeleton_rig(m, ds, joint_map=mapping, corrective=not no_corrective,
                                         components=components, progress=b.counter())
            else:
                rig_ = fit_rig(m, joints=joints, joint_map=mapping, seed=seed,
                               corrective=not no_corrective, components=components,
                               progress=b.counter())
        rig_.meta.setdefault("figures", {})["seconds"] = round(time.perf_counter() - t0, 3)
        path = save_rig(rig_, output, overwrite=overwrite)
        d = describe_rig(path)
        f = d["figures"]
        cor = d["corrective"]
        what = ("no corrective (skinning alone scored best on the captured frames held out "
                "of the corrective's fit)" if cor is None else
                f"{cor['kind']} corrective of {cor['components']} shapes")
        ps = f.get("pose_surface_mean_pct")
        info(f"wrote {path}: {d['joints']} joints ({d['humanoid_labels']} labelled), "
             f"{len(d['motions'])} motions, {what}; captured frames: skinning mean "
             f"{f['skinning_mean_pct']:.3g} %" + (f", pose to surface {ps:.3g} %"
                                                   if ps is not None else "")
             + f" of the diagonal, {f['seconds']:.1f} s")
