"""The fitted model: a codec trained on a dataset, every frame's latent code, its evaluation.

`train.py` fits and writes a model directory, `store.py` opens one, `evaluate.py` measures it
against a dataset, `report.py` writes the Markdown report of that measurement and
`eval_job.py` is the two as one call (`dynsurf eval`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dynsurf.exports import lazy_exports

if TYPE_CHECKING:
    from dynsurf.model.eval_job import EvalOptions, EvalResult, evaluate_to_files
    from dynsurf.model.evaluate import evaluate
    from dynsurf.model.store import Model, load_model
    from dynsurf.model.train import TrainParams, TrainResult, train, train_model

#: exported name -> the module that defines it (imported on first use)
_HOME = {
    "TrainParams": "dynsurf.model.train",
    "TrainResult": "dynsurf.model.train",
    "train": "dynsurf.model.train",
    "train_model": "dynsurf.model.train",
    "Model": "dynsurf.model.store",
    "load_model": "dynsurf.model.store",
    "evaluate": "dynsurf.model.evaluate",
    "EvalOptions": "dynsurf.model.eval_job",
    "EvalResult": "dynsurf.model.eval_job",
    "evaluate_to_files": "dynsurf.model.eval_job",
}

__all__ = ["EvalOptions", "EvalResult", "Model", "TrainParams", "TrainResult", "evaluate",
           "evaluate_to_files", "load_model", "train", "train_model"]


#: the names above, each imported from its module on first use (dynsurf/exports.py)
__getattr__, __dir__ = lazy_exports(__name__, _HOME, __all__)
