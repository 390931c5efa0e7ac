"""`dynsurf rig MODEL -o RIG`: fit the character's skeleton, skin, poses and corrective from
its captured motions (docs/rig.md)."""

from __future__ import annotations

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
        from dynsurf.rig.make import RigParams, make_rig

        check_number("--joints", joints, low=1)
        check_number("--components", components, low=1, high=64)
        params = RigParams(joints=joints, joint_map=joint_map, components=components,
                           corrective=not no_corrective, skeleton=skeleton, dataset=dataset,
                           seed=seed)
        with bars() as b:
            r = make_rig(model, output, params, overwrite=overwrite, progress=b.counter())
        what = ("no corrective (skinning alone scored best on the captured frames held out "
                "of the corrective's fit)" if r.corrective_kind is None else
                f"{r.corrective_kind} corrective of {r.corrective_components} shapes")
        ps = r.pose_surface_mean_pct
        info(f"wrote {r.path}: {r.joints} joints ({r.humanoid_labels} labelled), "
             f"{r.motions} motions, {what}; captured frames: skinning mean "
             f"{r.skinning_mean_pct:.3g} %" + (f", pose to surface {ps:.3g} %"
                                                 if ps is not None else "")
             + f" of the diagonal, {r.seconds:.1f} s")
