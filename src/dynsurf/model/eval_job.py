"""The evaluation as one call from a model and a dataset to its figures and files (`dynsurf
eval`): the outputs checked before any work (a JSON file, a report folder), the model and
dataset opened, `evaluate` run, then the JSON written and the report drawn. The verb maps
its flags to `EvalOptions` and prints the result."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dynsurf.atomic import atomic_write_json, file_kind, prepare_output
from dynsurf.data.dataset import Dataset
from dynsurf.errors import InputError
from dynsurf.model.evaluate import evaluate
from dynsurf.model.report import REPORT_KIND, write_report
from dynsurf.model.store import load_model

__all__ = ["EvalOptions", "EvalResult", "evaluate_to_files"]


@dataclass(frozen=True)
class EvalOptions:
    """What to measure and write: Hausdorff on `hausdorff_frames` frames per split, the
    figures as JSON at `json_path` (None: not written), the Markdown report in `report`
    (None: none) with the latent-size sweep `sweep_json` tabulated in it."""

    hausdorff_frames: int = 8
    json_path: Path | None = None
    report: Path | None = None
    sweep_json: Path | None = None

    def check(self) -> None:
        """One error for the first option that cannot be honoured, before any evaluation:
        a negative frame count, or an output that cannot be written or replaced there."""
        if self.hausdorff_frames < 0:
            raise InputError(f"--hausdorff-frames must be at least 0, got "
                             f"{self.hausdorff_frames}")
        if self.json_path is not None:  # a folder, a path under a file, inside an artifact
            prepare_output(self.json_path, overwrite=True, kind=file_kind("JSON file"))
        if self.report is not None:
            prepare_output(self.report, overwrite=True, kind=REPORT_KIND)


@dataclass(frozen=True)
class EvalResult:
    """The figures (`figures`: the JSON-ready dict of docs/codecs.md's schema) and the files
    written (`json_path`, `report_file`: DIR/report.md; None where not asked for)."""

    figures: dict[str, Any]
    json_path: Path | None
    report_file: Path | None


def evaluate_to_files(model: str | Path, dataset: str | Path, options: EvalOptions, *,
                      progress: Callable[[int, int, str], None] | None = None) -> EvalResult:
    """Evaluate the model directory `model` against the dataset directory `dataset` and write
    what `options` asks for; `progress(done, total, motion)` after each motion."""
    options.check()
    m = load_model(model)
    ds = Dataset.open(dataset)
    figures = evaluate(m, ds, hausdorff_frames=options.hausdorff_frames, progress=progress)
    if options.json_path is not None:
        atomic_write_json(options.json_path, figures)
    report_file = None
    if options.report is not None:
        write_report(m, ds, figures, options.report, sweep_json=options.sweep_json)
        report_file = options.report / "report.md"
    return EvalResult(figures, options.json_path, report_file)
