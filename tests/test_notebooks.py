"""The notebooks: committed clean, and the harvest ones run headless on short runs."""

import os
from pathlib import Path

import pytest

from canopies_drake.cli import main

nbformat = pytest.importorskip("nbformat", reason="notebook tests need the nbformat package")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
ALL = sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb"))


def test_every_experiment_has_a_notebook():
    assert set(ALL) >= {
        "autonomous_harvest",
        "compare_runs",
        "hand_guiding_validation",
        "posture_validation",
        "safety_validation",
        "semi_autonomous_harvest",
    }


@pytest.mark.parametrize("name", ALL)
def test_notebooks_are_committed_valid_and_without_outputs(name):
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    nbformat.validate(nb)
    assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# ")
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None
    sources = "".join(c.source for c in nb.cells)
    assert "canopies_drake import analysis" in sources and "format_verdict" in sources


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    for scenario, name, duration in (
        ("semi_autonomous_harvest", "semi", 6.0),  # help is asked at ~4.5 s
        ("autonomous_harvest", "auto", 3.0),
        ("safety_validation", "safety", 2.0),
        ("hand_guiding_validation", "hand", 5.0),  # through the free-space push
        ("posture_without", "without", 6.0),  # through the first push and release
        ("posture_with", "with", 6.0),
    ):
        argv = ["run", scenario, "--out", str(out), "--name", name, "--no-recording"]
        argv += ["--set", f"duration={duration}"]
        if scenario.endswith("harvest"):
            argv += ["--set", "perception=scripted"]
        assert main(argv) == 0
    return out


@pytest.mark.parametrize(
    "name, variable, folders",
    [
        ("autonomous_harvest", "CANOPIES_RUN", ["auto"]),
        ("semi_autonomous_harvest", "CANOPIES_RUN", ["semi"]),
        ("safety_validation", "CANOPIES_RUN", ["safety"]),
        ("hand_guiding_validation", "CANOPIES_RUN", ["hand"]),
        ("posture_validation", "CANOPIES_RUNS", ["without", "with"]),
        ("compare_runs", "CANOPIES_RUNS", ["auto", "semi", "safety"]),
    ],
)
def test_notebook_executes_and_draws_figures(runs_dir, monkeypatch, name, variable, folders):
    nbclient = pytest.importorskip("nbclient", reason="notebook tests need nbclient")
    pytest.importorskip("ipykernel", reason="notebook tests need ipykernel")
    monkeypatch.setenv(variable, os.pathsep.join(str(runs_dir / f) for f in folders))
    monkeypatch.setenv("MPLBACKEND", "Agg")  # %matplotlib inline overrides it in the kernel
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=120,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    )
    client.execute()  # raises CellExecutionError on the first failing cell
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert any("image/png" in o.get("data", {}) for o in outputs)
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert all(f"{f}: FAIL" in text or f"{f}: PASS" in text for f in folders)
