"""The notebooks: committed clean, the harvest ones run headless on short runs, the campaign
one on a small synthetic campaign table (and, slow, on the smoke campaign it runs itself)."""

import os
from pathlib import Path

import pytest

from canopies_drake.campaign.results import empty_row, write_table
from canopies_drake.campaign.spec import Axis, CampaignSpec, spec_yaml
from canopies_drake.cli import main

nbformat = pytest.importorskip("nbformat", reason="notebook tests need the nbformat package")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
ALL = sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb"))


def test_every_experiment_has_a_notebook():
    assert set(ALL) >= {
        "autonomous_harvest",
        "campaign",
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


# --- the campaign notebook -----------------------------------------------------------------------


def _execute(name: str, timeout: int = 120):
    nbclient = pytest.importorskip("nbclient", reason="notebook tests need nbclient")
    pytest.importorskip("ipykernel", reason="notebook tests need ipykernel")
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=timeout,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    )
    client.execute()  # raises CellExecutionError on the first failing cell
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    images = sum("image/png" in o.get("data", {}) for o in outputs)
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    return images, text


def _small_campaign(folder: Path, runs: int = 24) -> Path:
    """A campaign folder with the real table schema (results.py) and made-up outcomes: a
    numeric and a text axis, passes and failures, one run with an error, harvest figures."""
    spec = CampaignSpec(
        scenario="random_row_harvest",
        runs=runs,
        seed=1,
        axes=[
            Axis(path="operator.reaction_delay", uniform=[0.5, 5.0]),
            Axis(
                path="hierarchy", choice_text=["figure10_admittance", "figure11_admittance_posture"]
            ),
        ],
    )
    rows = []
    for i in range(runs):
        delay = 0.5 + 4.5 * i / runs
        row = empty_row(
            i, {"operator.reaction_delay": delay, "hierarchy": spec.axes[1].choice_text[i % 2]}
        )
        passed = delay < 3.5
        row.update(
            passed=passed and i != 7,
            error="RuntimeError: boom" if i == 7 else None,
            bunches_present=3,
            bunches_occluded=1,
            bunches_in_box=3 if passed else 1,
            all_bunches_in_box=passed,
            finished=passed,
            safety_respected=i != 20,
            help_requests=1 + (i % 5 == 0),
            help_requests_occluded=1,
            seconds_per_bunch=15.0 + delay,
            min_cbf_margin_joint_limits=0.1,
            min_cbf_margin_self_collisions=0.04 - 0.001 * i,
            min_cbf_margin_virtual_walls=-0.0015 if i == 20 else 0.2,
            replay=f"canopies-drake run random_row_harvest --set operator.reaction_delay={delay}",
        )
        rows.append(row)
    folder.mkdir()
    (folder / "campaign.yaml").write_text(spec_yaml(spec))
    write_table(spec, rows, folder / "results.parquet")
    return folder


def test_campaign_notebook_executes_and_draws_figures(tmp_path, monkeypatch):
    folder = _small_campaign(tmp_path / "campaign")
    monkeypatch.setenv("CANOPIES_CAMPAIGN", str(folder))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    images, text = _execute("campaign")
    assert images == 3  # rates per axis, margins per task, seconds per bunch
    assert f"{folder}: 24 runs" in text and "passed 15 of 24 runs" in text
    assert "9 of 24 runs failed" in text and "000007  RuntimeError: boom" in text
    assert "canopies-drake run random_row_harvest --set operator.reaction_delay=" in text
    assert "no failure kept its run folder" in text


@pytest.mark.slow
def test_campaign_notebook_runs_the_smoke_campaign_without_a_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("CANOPIES_CAMPAIGN", raising=False)
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # where the kernel's temporary folder goes
    monkeypatch.setenv("MPLBACKEND", "Agg")
    images, text = _execute("campaign", timeout=900)
    assert images == 3
    assert "spec      smoke (matches configs/campaigns/smoke.yaml)" in text
    assert "4 of 4 runs failed" in text  # the smoke runs stop before any harvest
    assert ": FAIL (" in text  # the first failure's own run folder, loaded
    assert [p.name for p in tmp_path.iterdir()][0].startswith("canopies-campaign-")
