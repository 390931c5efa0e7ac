"""An output never goes inside a dynsurf artifact (dataset, model, graph, character): a file
written there would alter the artifact (`eval --json DATASET/dataset.json` replaced the
dataset's manifest; `export DATASET -o DATASET/x.npz` added a file the dataset does not list),
so every output check (`dynsurf.atomic.check_parent`) refuses it, naming the artifact, before
any work and without touching the artifact."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from tests._artifacts import Artifacts, build_artifacts, copy_artifact
from tests.test_untrusted_artifacts import assert_one_line_error, run_cli


@pytest.fixture(scope="module")
def art(tmp_path_factory: pytest.TempPathFactory) -> Artifacts:
    return build_artifacts(tmp_path_factory.mktemp("art"))


def tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def fresh(art: Artifacts, tmp_path: Path) -> Artifacts:
    return Artifacts(copy_artifact(art.dataset, tmp_path / "ds"),
                     copy_artifact(art.model, tmp_path / "model"),
                     copy_artifact(art.graph, tmp_path / "graph"),
                     copy_artifact(art.character, tmp_path / "c.character"), art.capture)


def commands(a: Artifacts) -> list[tuple[Path, list[object]]]:
    """(artifact that must stay untouched, CLI arguments writing inside it)."""
    return [
        (a.dataset, ["eval", a.model, a.dataset, "--json", a.dataset / "dataset.json", "-q"]),
        (a.model, ["eval", a.model, a.dataset, "--json", a.model / "model.json", "-q"]),
        (a.model, ["eval", a.model, a.dataset, "--report", a.model / "report", "-q"]),
        (a.dataset, ["export", a.dataset, "-o", a.dataset / "x.npz", "--format", "npz"]),
        (a.dataset, ["export", a.dataset, "-o", a.dataset / "sub" / "walk", "--format", "obj",
                     "--sequence", "walk"]),
        (a.dataset, ["import", a.capture, "-o", a.dataset / "inner"]),
        (a.model, ["graph", a.model, "-o", a.model / "graph"]),
        (a.graph, ["bundle", a.model, a.graph, "-o", a.graph / "c.character"]),
        (a.character, ["export", a.character, "-o", a.character / "c.glb"]),
        (a.model, ["train", a.dataset, "-o", a.model / "m", "--codec", "pca", "--latent", "2"]),
    ]


@pytest.mark.parametrize("case", range(10))
def test_an_output_inside_an_artifact_is_refused(art: Artifacts, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str],
                                                 case: int) -> None:
    a = fresh(art, tmp_path)
    target, args = commands(a)[case]
    before = tree_digest(target)
    code, out = run_cli(capsys, *args)
    assert_one_line_error(code, out, "inside", str(target))
    assert tree_digest(target) == before


def test_an_output_through_a_symlink_into_an_artifact_is_refused(
        art: Artifacts, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = fresh(art, tmp_path)
    (tmp_path / "out").symlink_to(a.dataset)
    before = tree_digest(a.dataset)
    code, out = run_cli(capsys, "eval", a.model, a.dataset, "--json",
                        tmp_path / "out" / "dataset.json", "-q")
    assert_one_line_error(code, out, "inside")
    assert tree_digest(a.dataset) == before


def test_an_output_beside_an_artifact_is_fine(art: Artifacts, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    a = fresh(art, tmp_path)
    code, out = run_cli(capsys, "eval", a.model, a.dataset, "--json", tmp_path / "e.json", "-q")
    assert code == 0, out
    assert (tmp_path / "e.json").is_file()


def test_eval_json_into_a_missing_folder_fails_before_evaluating(
        art: Artifacts, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "f").write_text("a file")
    code, out = run_cli(capsys, "eval", art.model, art.dataset, "--json",
                        tmp_path / "f" / "e.json", "-q")
    assert_one_line_error(code, out, "parent")
    code, out = run_cli(capsys, "eval", art.model, art.dataset, "--json", tmp_path, "-q")
    assert_one_line_error(code, out, str(tmp_path))


def test_graph_report_inside_the_new_graph_fails_before_the_build(
        art: Artifacts, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out = run_cli(capsys, "graph", art.model, "-o", tmp_path / "g", "--report",
                        tmp_path / "g" / "rep")
    assert_one_line_error(code, out, "inside the graph")
    assert not (tmp_path / "g").exists()  # refused before building anything


@pytest.mark.parametrize("array", ["vertices", "root"])
@pytest.mark.parametrize("verb", ["train", "eval", "export", "graph"])
def test_a_dataset_with_non_finite_positions_is_refused_naming_file_and_frame(
        art: Artifacts, tmp_path: Path, capsys: pytest.CaptureFixture[str], array: str,
        verb: str) -> None:
    """An edited or corrupt dataset holding NaN: one error naming the array file and the
    frame (was a LinAlgError traceback from train, NaN written by export, and an error naming
    the model's roots.npz, an output, for a non-finite root)."""
    import numpy as np

    ds = copy_artifact(art.dataset, tmp_path / "ds")
    f = ds / "sequences" / "run" / f"{array}.npy"
    a = np.load(f)
    a[7, ..., 1] = np.inf if array == "root" else np.nan
    np.save(f, a)
    args: dict[str, list[object]] = {
        "train": ["train", ds, "-o", tmp_path / "m", "--codec", "pca", "--latent", "2"],
        "eval": ["eval", art.model, ds],
        "export": ["export", ds, "-o", tmp_path / "x.npz", "--format", "npz",
                   "--sequence", "run"],
        "graph": ["graph", ds, "-o", tmp_path / "g"],
    }
    code, out = run_cli(capsys, *args[verb])
    assert_one_line_error(code, out, str(f), "frame 7", "NaN")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]  # nothing written


def test_append_through_a_symlinked_dataset_names_the_real_one(
        art: Artifacts, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Was `refusing to replace it: it is a symbolic link ... nothing was deleted`, a message
    about replacing when the user appended."""
    ds = copy_artifact(art.dataset, tmp_path / "ds")
    (tmp_path / "link").symlink_to(ds)
    before = tree_digest(ds)
    code, out = run_cli(capsys, "import", art.capture, "-o", tmp_path / "link", "--append")
    assert_one_line_error(code, out, "symbolic link", str(ds.resolve()))
    assert "replace it" not in out
    assert tree_digest(ds) == before and (tmp_path / "link").is_symlink()


def test_a_second_training_of_the_same_model_is_refused_at_once(
        art: Artifacts, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two `train -o same` at once: the second trained in full (deleting and overwriting the
    first's checkpoint) and then failed with `already exists`, leaving its checkpoint. Now the
    running one holds the claim and the second is refused before it reads anything."""
    from dynsurf.model.train import training_claim

    out = tmp_path / "m"
    args = ["train", art.dataset, "-o", out, "--codec", "pca", "--latent", "2"]
    with training_claim(out):  # what a running `dynsurf train -o m` holds
        code, text = run_cli(capsys, *args)
        assert_one_line_error(code, text, "another dynsurf process is training", str(out))
        assert sorted(p.name for p in tmp_path.iterdir()) == []
    code, text = run_cli(capsys, *args)  # released when that run ends
    assert code == 0, text
    assert (out / "model.json").is_file()
