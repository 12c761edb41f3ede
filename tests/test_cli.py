"""The command line: a run writes a complete folder; bad input is one clear error, no folder."""

import json
import shlex
import subprocess
import sys

import numpy as np
import pytest
import yaml

from canopies_drake import cli
from canopies_drake.analysis import load_run
from canopies_drake.cli import main
from canopies_drake.config import CONFIGS_DIR, load_typed
from canopies_drake.scenarios import Scenario, load_scenario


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


HOME = str(CONFIGS_DIR / "scenarios" / "home_pose.yaml")

#: Input that once gave a traceback, ran silently with NaN, tripped a Drake assertion, hung, or
#: was refused for the wrong reason or blamed on the wrong argument (issue 14, section 3): each
#: is one line naming the argument or the key, and the expected form.
BAD_RUNS = [
    (["--name", "../x"], "--name: expected a run folder name, one path component"),
    (["--name", ".hidden"], "--name: expected a run folder name"),
    (["--name", ""], "--name: expected a run folder name"),
    (["--set", "vineyard.post_xs=[]"], "vineyard.post_xs: expected 2..100 posts"),
    (
        ["--set", "vineyard.cane_height=.nan"],
        "vineyard.cane_height: expected a height in (0, post_height = 2.1] m, got nan",
    ),
    (
        ["--set", "vineyard.bunches=[{name: b, peduncle_top: [.nan, 0.8, 1.6]}]"],
        "vineyard.bunches[0].b.peduncle_top[0]: expected a number in [-100, 100] m, got nan",
    ),
    (
        ["--set", "station.wrist_ft.force_noise_std=.nan"],
        "station.wrist_ft.force_noise_std: expected a number in [0, 100] N, got nan",
    ),
    (["--set", "station.wrist_ft.seed=-1"], "station.wrist_ft.seed: expected an integer 0.."),
    (
        ["--set", "recording_fps=.inf"],
        "recording_fps: expected a frame rate in (0, 1 / station.time_step = 100] Hz, got inf",
    ),
    (["--set", "hierarchy=nope"], "hierarchy: expected one of figure10_admittance, "),
    (
        ["--set", "initial_base_pose=[.nan,0,0]"],
        "initial_base_pose[0]: expected a number in [-100, 100]",
    ),
    (
        ["--set", "station.servo.arm=[.nan,1]"],
        "station.servo.arm[0]: expected a number in (0, 1e+08], got nan",
    ),
    (
        ["--set", "vineyard.random_bunches.count=10000"],
        "vineyard.random_bunches.count: expected an integer 0..100 bunches, got 10000",
    ),
    (["--set", "duration=.inf"], "duration: expected a positive time in s, from station.time_step"),
    # Numbers to Drake's loader and so to --set (YAML 1.1 made them strings), out of range here.
    (["--set", "duration=1e9"], "duration: expected a positive time in s, from station.time_step"),
    (["--set", "duration=1e6"], "to 3600, got 1000000.0"),
    (["--set", "duration=1e-9"], "to 3600, got 1e-09"),
    (["--set", "duration=-5"], "duration: expected a positive time in s"),
]


@pytest.mark.parametrize("extra, message", BAD_RUNS, ids=[" ".join(a) for a, _ in BAD_RUNS])
def test_each_bad_run_argument_is_one_line_status_2_and_no_folder(tmp_path, capsys, extra, message):
    runs = tmp_path / "runs"
    assert main(["run", "home_pose", "--out", str(runs), "--no-recording", *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    if extra[0] == "--set":  # the --set argument is blamed, not the scenario file under it
        key = extra[1].partition("=")[0]
        assert err.startswith(f"canopies-drake: error: --set {key} (over {HOME}): "), err
    assert not runs.exists() or not any(runs.iterdir())


#: ``run --hardware`` where it cannot run, each one line and status 2 before any folder or LCM.
BAD_HARDWARE_RUNS = [
    (["home_pose", "--hardware"], "--hardware: only a harvest scenario runs on the robot, got "),
    (["autonomous_harvest", "--hardware"], "--hardware: perception: on the robot the images"),
    (["autonomous_harvest", "--lcm-url", "udpm://239.255.76.67:7667"], "--lcm-url: only with"),
    (
        ["autonomous_harvest", "--hardware", "--lcm-url", "http://robot"],
        "--lcm-url: lcm_buses.default.lcm_url: expected '' (LCM's default) or an LCM URL",
    ),
    (
        ["autonomous_harvest", "--hardware", "--set", "perception=scripted", "--meshcat"],
        "--meshcat: there is no simulated scene to show on hardware",
    ),
]


@pytest.mark.parametrize(
    "argv, message", BAD_HARDWARE_RUNS, ids=[" ".join(a) for a, _ in BAD_HARDWARE_RUNS]
)
def test_a_run_that_cannot_go_on_hardware_is_one_line_and_no_folder(
    tmp_path, capsys, argv, message
):
    runs = tmp_path / "runs"
    assert main(["run", *argv, "--out", str(runs)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not runs.exists() or not any(runs.iterdir())


@pytest.mark.parametrize("scenario", ["home_pose", "semi_autonomous_harvest", "safety_validation"])
def test_an_unknown_hierarchy_is_refused_for_every_experiment(tmp_path, capsys, scenario):
    runs = tmp_path / "runs"
    assert main(["run", scenario, "--out", str(runs), "--set", "hierarchy=figure99"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "hierarchy: expected one of " in err and "'figure99'" in err
    assert not runs.exists() or not any(runs.iterdir())


@pytest.mark.parametrize("depth", ["-1", "one"])
def test_a_bad_diagram_depth_is_one_line_and_no_file(tmp_path, capsys, depth):
    out = tmp_path / "d.dot"
    assert main(["diagram", "home_pose", "--depth", depth, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"canopies-drake: error: --depth: expected an integer >= 0, got {depth!r}\n"
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run"], "canopies-drake run: error: the following arguments are required: scenario"),
        (["run", "home_pose", "--bogus"], "canopies-drake: error: unrecognized arguments: --bogus"),
        (["campaign"], "canopies-drake campaign: error: the following arguments are required"),
        (["fly"], "canopies-drake: error: argument command: invalid choice: 'fly'"),
    ],
)
def test_a_usage_error_is_one_line_and_status_2(capsys, argv, message):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.count("\n") == 1 and err.startswith(message), err


def test_report_into_a_reader_that_stops_is_quiet_and_status_0(tmp_path):
    """``report DIR | head -1``: the reader closes the pipe after a line; more than a pipe's
    buffer (64 KiB) of report is still to come, and writing it must not raise. (The run's
    summary.json is JSON: no NaN, which an unchecked noise std once put there.)"""
    argv = ["run", "home_pose", "--out", str(tmp_path), "--name", "r", "--no-recording"]
    assert main(argv + ["--set", "duration=0.2"]) == 0
    summary = (tmp_path / "r" / "summary.json").read_text()
    json.loads(summary, parse_constant=lambda c: pytest.fail(f"{c} in summary.json: not JSON"))
    with (tmp_path / "r" / "events.jsonl").open("a") as f:
        for i in range(2000):
            f.write(json.dumps({"time": 0.1 * i, "kind": "transition", "phase": "detect"}) + "\n")
    report = shlex.join([sys.executable, "-m", "canopies_drake.cli", "report", str(tmp_path / "r")])
    done = subprocess.run(
        ["bash", "-o", "pipefail", "-c", f"{report} | head -1"], capture_output=True, text=True
    )
    assert done.returncode == 0 and done.stderr == "", done.stderr
    assert done.stdout == "r: PASS ()\n"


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


@pytest.mark.parametrize("name", sorted(p.stem for p in (CONFIGS_DIR / "scenarios").glob("*.yaml")))
def test_diagram_draws_the_diagram_run_builds(tmp_path, name):
    """Every scenario's drawing has the systems of the diagram ``run`` simulates, and only
    the experiment's: no FSM in a lab or hold run, no controller in a hold run."""
    from canopies_drake.runner import build_diagram

    out = tmp_path / "d.dot"
    assert main(["diagram", name, "--out", str(out), "--set", "perception=scripted"]) == 0
    dot = out.read_text()
    built = build_diagram(load_scenario(name, ["perception=scripted"])).diagram
    # Systems named by the builders (a default name holds the system's address, new each build).
    names = [system.get_name() for system in built.GetSystems() if "@" not in system.get_name()]
    assert names and all(n in dot for n in names), [n for n in names if n not in dot]
    experiment = load_scenario(name).experiment
    assert ("harvest_fsm" in dot) == (experiment == "harvest")
    assert ("hqp_controller" in dot) == (experiment != "hold")


def test_diagram_writes_the_graphviz_of_every_layer(tmp_path, capsys):
    out = tmp_path / "harvest.dot"
    args = ["diagram", "semi_autonomous_harvest", "--out", str(out), "--set", "perception=scripted"]
    assert main(args) == 0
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


def test_list_names_every_scenario_with_its_description(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in out]
    assert names == sorted(p.stem for p in (CONFIGS_DIR / "scenarios").glob("*.yaml"))
    assert "semi_autonomous_harvest" in names and all(len(line.split()) > 3 for line in out)


def test_report_prints_the_verdict_figures_and_events(tmp_path, capsys):
    argv = ["run", "home_pose", "--out", str(tmp_path), "--name", "r", "--no-recording"]
    assert main(argv + ["--set", "duration=0.3"]) == 0
    capsys.readouterr()
    assert main(["report", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("r: PASS")
    assert "max_home_deviation:" in out and "real_time_factor:" in out and "events (0):" in out


@pytest.mark.parametrize(
    "make_folder, message",
    [
        (lambda p: p / "missing", "does not exist"),
        (lambda p: (p / "empty").mkdir() or p / "empty", "is incomplete: missing"),
    ],
)
def test_report_of_a_bad_folder_is_one_clear_error(tmp_path, capsys, make_folder, message):
    folder = make_folder(tmp_path)
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err
    assert message in err and str(folder) in err and err.count("\n") == 1


@pytest.mark.parametrize(
    "raised, status, reason",
    [(KeyboardInterrupt, 130, "KeyboardInterrupt"), (RuntimeError, 1, "RuntimeError: boom")],
)
def test_a_stopped_run_leaves_a_complete_folder_marked_interrupted(
    tmp_path, capsys, monkeypatch, raised, status, reason
):
    """Ctrl-C (or a failure) after the first simulated chunk, through the progress bar."""

    def stop(self, t, duration, wall):
        if t >= 0.5:
            raise raised("boom") if raised is RuntimeError else raised()

    monkeypatch.setattr(cli.ProgressBar, "__call__", stop)
    monkeypatch.setattr(cli.sys.stderr, "isatty", lambda: True)
    argv = ["run", "home_pose", "--out", str(tmp_path), "--name", "r", "--set", "duration=2.0"]
    assert main(argv) == status
    err = capsys.readouterr().err
    folder = tmp_path / "r"
    assert f"run interrupted at t = 0.50 s ({reason})" in err and str(folder) in err
    assert [p.name for p in tmp_path.iterdir()] == ["r"]  # published, nothing partial
    run = load_run(folder)  # every file there and readable
    assert run.summary["interrupted"] == {"reason": reason, "at_s": 0.5}
    assert run.summary["verdict"]["interrupted"] and not run.summary["verdict"]["pass"]
    assert run.t[-1] == pytest.approx(0.5) and (folder / "recording.html").stat().st_size > 2e6
    assert main(["report", str(folder)]) == 0
    assert f"interrupted at t = 0.50 s: {reason}" in capsys.readouterr().out


def test_meshcat_run_prints_the_viewer_url_and_does_not_wait_without_a_terminal(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.setattr(cli.sys.stdin, "isatty", lambda: False)
    argv = ["run", "home_pose", "--out", str(tmp_path), "--meshcat", "--no-recording"]
    assert main(argv + ["--set", "duration=0.3"]) == 0
    out = capsys.readouterr().out
    assert "meshcat: http://" in out and "run folder:" in out
