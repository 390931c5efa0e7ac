"""eval --report with a latent-size sweep table."""

from __future__ import annotations

import json

import pytest

from dynsurf.codec.base import FitConfig
from dynsurf.errors import InputError
from dynsurf.model.evaluate import evaluate
from dynsurf.model.report import sweep_table, write_report
from dynsurf.model.store import load_model
from dynsurf.model.train import train_model
from tests.codec._datasets import build_dataset


@pytest.mark.slow
def test_report_with_a_sweep_of_latent_sizes(tmp_path, capture_source):
    ds = build_dataset(
        capture_source, tmp_path / "ds", pieces=(slice(0, 20), slice(20, 32)),
        names=("walk", "turn"))
    rows, results = [], {}
    for k in (2, 6):
        out = train_model(ds, tmp_path / f"m{k}", codec_name="pca",
                          config=FitConfig(latent_dim=k), holdout=["turn"])
        results[k] = evaluate(load_model(out), ds, hausdorff_frames=1, interpolation_pairs=2)
        o = results[k]["overall"]
        rows.append({"dataset": "ds", "codec": "pca", "latent_dim": k,
                     "ratio_raw": results[k]["sizes"]["ratio_raw"],
                     "mean_pct_all": o["all"]["mean_error_pct_diag"],
                     "mean_pct_validation": o["validation"]["mean_error_pct_diag"],
                     "max_pct_all": o["all"]["max_error_pct_diag"]})
    sweep = tmp_path / "sweep.json"
    sweep.write_text(json.dumps({"rows": rows}))
    table = sweep_table(sweep).splitlines()
    assert len(table) == 2 + 2 and "| ds | pca | 2 |" in table[2] and "| 6 |" in table[3]
    md = write_report(load_model(tmp_path / "m6"), ds, results[6], tmp_path / "rep",
                      sweep_json=sweep).read_text()
    assert "Table 1" in md and "| ds | pca | 6 |" in md
    # the unseen heat-map frame comes from the validation frames of a trained sequence
    assert "unseen frame ['walk'," in md
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    with pytest.raises(InputError, match="sweep JSON"):
        sweep_table(bad)
