"""The command line: a run writes a complete folder; bad input is one clear error, no folder."""

import json

import numpy as np
import pytest
import yaml

from canopies_drake.cli import main
from canopies_drake.config import load_typed
from canopies_drake.scenarios import Scenario


def test_run_writes_a_complete_run_folder(tmp_path, capsys):
    assert (
        main(["run", "home_pose", "--out", str(tmp_path), "--name", "r", "--set", "duration=0.3"])
        == 0
    )
    folder = tmp_path / "r"
    assert "run folder" in capsys.readouterr().out
    names = {p.name for p in folder.iterdir()}
    assert {
        "scenario.yaml",
        "robot.yaml",
        "controller.yaml",
        "timeseries.npz",
        "summary.json",
        "recording.html",
    } <= names
    series = np.load(folder / "timeseries.npz")
    assert series["joint_position_measured"].shape == (len(series["t"]), 19)
    assert list(series["joint_position_measured_names"][:3]) == ["base_x", "base_y", "base_yaw"]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["simulated_time_s"] == 0.3 and summary["max_home_deviation"] < 0.01
    resolved = load_typed(Scenario, folder / "scenario.yaml")
    assert resolved.duration == 0.3
    html = (folder / "recording.html").read_text()
    # Meshcat's viewer alone is ~2.2 MB; the scene and its animation come on top.
    assert "<html" in html.lower() and len(html) > 2.35e6
    assert [p.name for p in tmp_path.iterdir()] == ["r"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "no_such_scenario"], "unknown scenario 'no_such_scenario'"),
        (["run", "home_pose", "--set", "station.tme_step=0.1"], "station.tme_step: unknown key"),
        (["run", "home_pose", "--set", "duration=soon"], "duration: expected a number"),
        (["run", "home_pose", "--set", "duration=-1"], "duration: expected a positive time"),
        (["run", "home_pose", "--set", "nokey"], "expected key.path=value"),
    ],
)
def test_bad_input_is_one_clear_error_and_no_folder(tmp_path, capsys, argv, message):
    assert main(argv + ["--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_unwritable_out_is_one_clear_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["run", "home_pose", "--out", str(blocker / "runs"), "--no-recording"]) == 2
    err = capsys.readouterr().err
    assert str(blocker) in err and err.count("\n") == 1
    assert blocker.read_text() == "not a directory"


def test_bad_robot_file_named_by_the_scenario_fails_before_a_folder(tmp_path, capsys):
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump({"robot_config": "missing_robot.yaml"}))
    assert main(["run", str(scenario), "--out", str(tmp_path / "runs")]) == 2
    assert "missing_robot.yaml: no such config file" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_diagram_writes_the_graphviz_of_every_layer(tmp_path, capsys):
    out = tmp_path / "harvest.dot"
    assert main(["diagram", "home_pose", "--out", str(out), "--set", "perception=scripted"]) == 0
    dot = out.read_text()
    assert dot.startswith("digraph")
    for layer in (
        "station",
        "perception",
        "trajectory_generator",
        "hqp_controller",
        "harvest_fsm",
        "ft_filter_left",
        "ft_filter_right",
        "human_operator",
    ):
        assert layer in dot
    assert [p.name for p in tmp_path.iterdir()] == ["harvest.dot"]
    assert main(["diagram", "home_pose", "--out", str(tmp_path / "no" / "x.dot")]) == 2
    assert "does not exist" in capsys.readouterr().err
