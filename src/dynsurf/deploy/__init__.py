"""Deploying a character outside dynsurf: glTF/GLB export and the static web player."""

from __future__ import annotations

from pathlib import Path

from dynsurf.errors import OutputError


def check_outside_bundle(output: str | Path, bundle: str | Path) -> None:
    """Refuse (`OutputError`) an output at or inside the character bundle it is made from: a
    bundle loads only the files its manifest lists, so anything written there would leave the
    character refusing to load."""
    out, root = Path(output).resolve(), Path(bundle).resolve()
    if out == root or root in out.parents:
        raise OutputError(f"is inside the character bundle {bundle} it is made from (a bundle "
                          "holds only the files it lists: it would no longer load); write it "
                          "elsewhere", path=output)
