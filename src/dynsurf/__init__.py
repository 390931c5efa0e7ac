"""dynsurf: compact, generative, interactively animatable characters from 4D capture.

The front door of the library: the handful of names a user needs, one per stage (docs/
architecture.md, "Stages"), loaded on first use (PEP 562), so `import dynsurf` stays cheap.
It sits above every layer: no module of the package imports it (the version is
`dynsurf.version`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dynsurf.exports import lazy_exports
from dynsurf.version import __version__

if TYPE_CHECKING:
    from dynsurf.bundle import Character, build_bundle, load_character
    from dynsurf.codec.base import FitConfig
    from dynsurf.data.dataset import Dataset
    from dynsurf.data.importer import import_motions
    from dynsurf.data.sample.generate import build_sample
    from dynsurf.deploy.glb import export_gltf
    from dynsurf.deploy.site import write_site
    from dynsurf.errors import DynsurfError
    from dynsurf.graph.make import make_graph
    from dynsurf.graph.params import GraphParams
    from dynsurf.graph.store import load_graph
    from dynsurf.model.store import Model, load_model
    from dynsurf.model.train import train_model
    from dynsurf.rig.build import fit_rig
    from dynsurf.rig.drive import drive_motion
    from dynsurf.synth.player import Player
    from dynsurf.view.render_job import render_character

#: exported name -> the module that defines it (imported on first use)
_HOME = {
    "DynsurfError": "dynsurf.errors",
    "Dataset": "dynsurf.data.dataset",
    "import_motions": "dynsurf.data.importer",
    "build_sample": "dynsurf.data.sample.generate",
    "FitConfig": "dynsurf.codec.base",
    "train_model": "dynsurf.model.train",
    "Model": "dynsurf.model.store",
    "load_model": "dynsurf.model.store",
    "GraphParams": "dynsurf.graph.params",
    "make_graph": "dynsurf.graph.make",
    "load_graph": "dynsurf.graph.store",
    "fit_rig": "dynsurf.rig.build",
    "drive_motion": "dynsurf.rig.drive",
    "Player": "dynsurf.synth.player",
    "Character": "dynsurf.bundle",
    "build_bundle": "dynsurf.bundle",
    "load_character": "dynsurf.bundle",
    "render_character": "dynsurf.view.render_job",
    "export_gltf": "dynsurf.deploy.glb",
    "write_site": "dynsurf.deploy.site",
}

__all__ = [
    "Character", "Dataset", "DynsurfError", "FitConfig", "GraphParams", "Model", "Player",
    "__version__", "build_bundle", "build_sample", "drive_motion", "export_gltf", "fit_rig",
    "import_motions", "load_character", "load_graph", "load_model", "make_graph",
    "render_character", "train_model", "write_site",
]


#: the names above, each imported from its module on first use (dynsurf/exports.py)
__getattr__, __dir__ = lazy_exports(__name__, _HOME, __all__)
