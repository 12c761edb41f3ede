"""Campaigns end to end: the same rows whatever the number of workers or the engine, a worker
crash costs its run only, and an interrupted campaign resumes into the same table."""

import json

import pyarrow.parquet as pq
import pytest
import yaml

from canopies_drake.campaign import (
    MACHINE_COLUMNS,
    CampaignInterrupted,
    load_campaign,
    read_results,
    run_campaign,
    run_parameters,
)
from canopies_drake.campaign.worker import TEST_ABORT_VARIABLE
from canopies_drake.cli import main


def _tiny(tmp_path, runs: int = 4):
    """A campaign of short hold runs (home_pose, 0.3 s): the machinery, cheaply."""
    path = tmp_path / "tiny.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "scenario": "home_pose",
                "runs": runs,
                "seed": 11,
                "overrides": ["duration=0.3"],
                "axes": [
                    {"path": "station.wrist_ft.force_noise_std", "uniform": [0.0, 0.1]},
                    {"path": "station.wrist_ft.seed", "integers": [0, 1000]},
                ],
            }
        )
    )
    return path


def _rows(table) -> list[dict]:
    """The table's rows without the columns that depend on the machine's load."""
    return [{k: v for k, v in r.items() if k not in MACHINE_COLUMNS} for r in table.to_pylist()]


def test_a_worker_that_aborts_costs_its_run_only(tmp_path, monkeypatch):
    spec = load_campaign(str(_tiny(tmp_path)))
    monkeypatch.setenv(TEST_ABORT_VARIABLE, "1")
    outcome = run_campaign(spec, tmp_path / "out", workers=2)
    rows = read_results(tmp_path / "out").to_pylist()
    assert [r["run"] for r in rows] == [0, 1, 2, 3]
    assert outcome.rows == 4 and outcome.errors == 1 and outcome.passed == 3
    crashed = rows[1]
    assert crashed["error"].startswith("worker died: signal SIGABRT")
    assert crashed["passed"] is False and crashed["simulated_time_s"] is None
    assert crashed["station.wrist_ft.seed"] == run_parameters(spec, 1)["station.wrist_ft.seed"]
    assert crashed["replay"].startswith("canopies-drake run home_pose --set duration=0.3 --set")
    for r in rows[:1] + rows[2:]:  # the others ran to their end on the other and fresh workers
        assert r["error"] is None and r["passed"] and r["simulated_time_s"] == pytest.approx(0.3)
        assert r["run_folder"] is None  # they passed
    assert crashed["run_folder"] is None  # a dead worker leaves no run to write
    # Runs 2 and 3 were handed out after run 1 killed its worker: they ran elsewhere.
    assert crashed["worker"] and crashed["worker"] not in {rows[2]["worker"], rows[3]["worker"]}


def test_an_interrupted_campaign_resumes_into_the_same_table(tmp_path, capsys):
    spec_path = _tiny(tmp_path, runs=2)
    out = tmp_path / "out"

    def ctrl_c_after_the_first_run(progress):
        if progress.session == 1:
            raise KeyboardInterrupt

    with pytest.raises(CampaignInterrupted) as info:
        run_campaign(
            load_campaign(str(spec_path)), out, workers=1, progress=ctrl_c_after_the_first_run
        )
    assert info.value.outcome.rows == 1
    assert read_results(out).num_rows == 1  # the table holds the finished run
    first = (out / "rows.jsonl").read_text()
    assert len(first.splitlines()) == 1

    # The same command resumes, here with one run more: two runs now, the first row kept.
    argv = ["campaign", str(spec_path), "--out", str(out), "--workers", "2", "--runs", "3"]
    assert main(argv) == 0
    assert "3 runs (3 passed, 0 failed, 0 with an error; 2 run now)" in capsys.readouterr().out
    record = (out / "rows.jsonl").read_text()
    assert record.startswith(first) and len(record.splitlines()) == 3
    resumed = read_results(out)
    assert resumed.column("run").to_pylist() == [0, 1, 2]
    assert yaml.safe_load((out / "campaign.yaml").read_text())["runs"] == 3

    # Nothing left to do: another session runs nothing and writes the same table.
    spec = load_campaign(str(spec_path), runs=3)
    assert run_campaign(spec, out, workers=1).session == 0
    assert read_results(out).equals(resumed)

    # And it is the table of an uninterrupted campaign on one worker, replaced after every run.
    whole = run_campaign(spec, tmp_path / "whole", workers=1, runs_per_worker=1)
    assert whole.session == 3
    whole_rows = read_results(tmp_path / "whole").to_pylist()
    assert len({r["worker"] for r in whole_rows}) == 3
    assert _rows(resumed) == _rows(read_results(tmp_path / "whole"))


# --- the smoke campaign: harvest runs ---------------------------------------------------------


@pytest.fixture(scope="module")
def smoke_local(tmp_path_factory):
    """The smoke campaign on 2 local workers, every run folder kept."""
    out = tmp_path_factory.mktemp("smoke") / "local2"
    run_campaign(load_campaign("smoke"), out, workers=2, keep_runs=True)
    return out


@pytest.mark.slow
def test_the_smoke_campaign_gives_the_same_rows_on_1_and_2_workers(smoke_local, tmp_path):
    spec = load_campaign("smoke")
    run_campaign(spec, tmp_path / "local1", workers=1)
    one, two = read_results(tmp_path / "local1"), read_results(smoke_local)
    assert one.schema.equals(two.schema)
    assert one.num_rows == two.num_rows == spec.runs
    assert [r["vineyard.random_bunches.seed"] for r in one.to_pylist()] == [
        run_parameters(spec, i)["vineyard.random_bunches.seed"] for i in range(spec.runs)
    ]
    # Only the folders differ: kept for every run on 2 workers, for the failed ones on 1.
    strip = [{k: v for k, v in r.items() if k != "run_folder"} for r in _rows(one)]
    assert strip == [{k: v for k, v in r.items() if k != "run_folder"} for r in _rows(two)]
    rows = two.to_pylist()
    assert all(r["error"] is None and r["simulated_time_s"] == pytest.approx(2.0) for r in rows)
    assert all(r["bunches_present"] == 3 and r["ticks_relaxed"] > 0 for r in rows)
    assert all(r["min_cbf_margin_virtual_walls"] is not None for r in rows)
    assert pq.read_schema(smoke_local / "results.parquet").names[:3] == [
        "run",
        "vineyard.random_bunches.seed",
        "station.wrist_ft.force_noise_std",
    ]
    # Every kept run folder holds what `canopies-drake run` writes, but the recording.
    folder = smoke_local / rows[0]["run_folder"]
    names = {p.name for p in folder.iterdir()}
    assert names == {
        "timeseries.npz",
        "events.jsonl",
        "scenario.yaml",
        "robot.yaml",
        "controller.yaml",
        "summary.json",
    }
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["verdict"]["pass"] == rows[0]["passed"]


@pytest.mark.slow
def test_ray_gives_the_local_rows_and_a_failed_row_for_a_crashed_worker(
    smoke_local, tmp_path, monkeypatch
):
    pytest.importorskip("ray")
    spec = load_campaign("smoke")
    monkeypatch.setenv(TEST_ABORT_VARIABLE, "2")
    outcome = run_campaign(spec, tmp_path / "ray", workers=2, engine="ray", keep_runs=True)
    ray_rows, local_rows = _rows(read_results(tmp_path / "ray")), _rows(read_results(smoke_local))
    assert outcome.rows == spec.runs and outcome.errors == 1
    assert ray_rows[2]["error"].startswith("worker died: ")
    assert ray_rows[2]["passed"] is False and ray_rows[2]["run_folder"] is None
    params = [a.path for a in spec.axes]
    assert [ray_rows[2][p] for p in params] == [local_rows[2][p] for p in params]
    assert ray_rows[:2] + ray_rows[3:] == local_rows[:2] + local_rows[3:]
