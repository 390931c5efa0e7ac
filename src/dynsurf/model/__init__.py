"""The fitted model: a codec trained on a dataset, every frame's latent code, its evaluation.

`train.py` fits and writes a model directory, `store.py` opens one, `evaluate.py` measures it
against a dataset and `report.py` writes the Markdown report of that measurement.
"""
