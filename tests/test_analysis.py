"""Run folders for notebooks: loading, clear errors, the paper's signals, and the figures."""

import dataclasses
import io
import json
import os
import shutil

import matplotlib

matplotlib.use("Agg")  # before anything imports pyplot: no GUI in tests

import numpy as np
import pytest
from matplotlib.figure import Figure

from canopies_drake import analysis as an
from canopies_drake.cli import main

SEMI_DURATION = 8.0  # the help request comes at ~4.5 s: the run ends inside the guided phase
#: One wrist viewpoint (straight on) keeps the semi-autonomous run short: help at ~4.5 s.
SEMI_OVERRIDES = ["--set", "harvest.views=[[0.0, 0.0]]"]


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    for scenario, name, duration, extra in (
        ("semi_autonomous_harvest", "semi", SEMI_DURATION, SEMI_OVERRIDES),
        ("autonomous_harvest", "auto", 3.0, []),
    ):
        argv = ["run", scenario, "--out", str(out), "--name", name, "--no-recording"]
        argv += ["--set", "perception=scripted", "--set", f"duration={duration}", *extra]
        assert main(argv) == 0
    return out


@pytest.fixture(scope="module")
def semi(runs_dir):
    return an.load_run(runs_dir / "semi")


@pytest.fixture(scope="module")
def auto(runs_dir):
    return an.load_run(runs_dir / "auto")


def test_load_run_reads_every_file_of_the_folder(semi, runs_dir):
    assert semi.path == runs_dir / "semi" and semi.name == "semi"
    assert semi.t[0] == 0.0 and np.all(np.diff(semi.t) > 0)
    assert semi.t[-1] == pytest.approx(SEMI_DURATION)
    for key, value in semi.signals.items():
        assert value.ndim == 2 and len(value) == len(semi.t), key
    assert semi.names["joint_position_measured"][:3] == ["base_x", "base_y", "base_yaw"]
    assert semi.signal("joint_position_measured").shape[1] == 19
    assert semi.column("wrench_S_left", "fz").shape == semi.t.shape
    assert [e["kind"] for e in semi.events][:4] == [
        "transition",
        "transition",
        "transition",
        "help_request",
    ]
    assert semi.summary["experiment"] == "harvest"
    assert semi.scenario["perception"] == "scripted"
    assert semi.scenario["duration"] == SEMI_DURATION
    assert len(semi.robot["joints"]) == 16
    assert semi.controller["period"] == 0.01


def test_unknown_signals_and_columns_are_named(semi):
    with pytest.raises(an.RunDataError, match="no signal 'nope'.*cbf_values"):
        semi.signal("nope")
    with pytest.raises(an.RunDataError, match="wrench_S_left.*no column 'fw'"):
        semi.column("wrench_S_left", "fw")


def test_a_missing_folder_is_an_error_naming_it(tmp_path):
    with pytest.raises(an.RunDataError, match=f"run folder {tmp_path / 'nope'} does not exist"):
        an.load_run(tmp_path / "nope")
    (tmp_path / "file").write_text("")
    with pytest.raises(an.RunDataError, match="is not a directory"):
        an.load_run(tmp_path / "file")


def test_a_missing_file_is_an_error_naming_the_folder_and_the_file(runs_dir, tmp_path):
    folder = shutil.copytree(runs_dir / "auto", tmp_path / "auto")
    (folder / "summary.json").unlink()
    (folder / "robot.yaml").unlink()
    with pytest.raises(an.RunDataError) as e:
        an.load_run(folder)
    assert str(folder) in str(e.value) and "missing summary.json, robot.yaml" in str(e.value)


@pytest.mark.parametrize(
    "file, content, message",
    [
        ("timeseries.npz", b"not a zip", "not a readable .npz archive"),
        ("events.jsonl", b'{"kind": "transition"}\n{oops\n', "line 2: not JSON"),
        ("events.jsonl", b"[1, 2]\n", "line 1: expected a JSON object"),
        ("summary.json", b'{"verdict": ', "not a readable JSON file"),
        ("scenario.yaml", b"duration: [1, 2", "not a readable YAML file"),
        ("robot.yaml", b"- a\n- b\n", "expected a YAML mapping, got list"),
    ],
)
def test_a_corrupt_file_is_an_error_naming_it(runs_dir, tmp_path, file, content, message):
    folder = shutil.copytree(runs_dir / "auto", tmp_path / "auto")
    (folder / file).write_bytes(content)
    with pytest.raises(an.RunDataError) as e:
        an.load_run(folder)
    assert str(folder / file) in str(e.value) and message in str(e.value)


def test_timeseries_without_time_or_with_ragged_signals_is_an_error(runs_dir, tmp_path):
    folder = shutil.copytree(runs_dir / "auto", tmp_path / "auto")
    np.savez(folder / "timeseries.npz", q=np.zeros((3, 2)))
    with pytest.raises(an.RunDataError, match="1-D time array 't'"):
        an.load_run(folder)
    with open(folder / "timeseries.npz", "wb") as f:
        np.savez(f, t=np.arange(3.0), q=np.zeros((4, 2)))
    with pytest.raises(an.RunDataError, match="signal 'q' has"):
        an.load_run(folder)


def test_guided_intervals_of_the_semi_autonomous_run(semi, auto):
    help_time = next(e["time"] for e in semi.events if e["kind"] == "help_request")
    from_events = an.guided_intervals(semi, source="events")
    # The run ends inside the guided phase: the interval closes at the last sample.
    assert from_events == [(help_time, semi.t[-1])]
    (start, end), *rest = an.guided_intervals(semi)  # from the logged mode signal
    assert not rest and abs(start - help_time) <= 0.02 and end == semi.t[-1]
    assert an.guided_intervals(semi, "left") == an.guided_intervals(semi)
    assert an.guided_intervals(semi, "right") == []
    assert an.guided_intervals(auto) == an.guided_intervals(auto, source="events") == []
    assert an.active_side(semi) == "left"


def test_guided_intervals_from_events_pair_start_and_end_per_arm(semi):
    events = [
        {"kind": "transition", "phase": "guided", "side": "left", "time": 1.0},
        {"kind": "guided_end", "phase": "close_gripper", "side": "left", "time": 2.5},
        {"kind": "transition", "phase": "guided", "side": "right", "time": 2.0},
        {"kind": "guided_end", "phase": "close_gripper", "side": "right", "time": 3.0},
        {"kind": "transition", "phase": "guided", "side": "left", "time": 5.0},
    ]
    run = dataclasses.replace(semi, events=events)
    assert an.guided_intervals(run, "left", "events") == [(1.0, 2.5), (5.0, semi.t[-1])]
    assert an.guided_intervals(run, "right", "events") == [(2.0, 3.0)]
    assert an.guided_intervals(run, source="events") == [(1.0, 3.0), (5.0, semi.t[-1])]


def test_normalized_joints_stay_within_their_limits(semi):
    nj = an.normalized_joints(semi)
    assert nj.names[:3] == ["torso_yaw", "torso_lift", "left_arm_1"] and len(nj.names) == 16
    assert nj.position.shape == nj.velocity.shape == (len(semi.t), 16)
    # Home: the lift at 0.15 m of [0, 0.30] is mid-range; torso yaw 0 of [-1.6, 3.0].
    assert nj.position[0, 1] == pytest.approx(0.0, abs=1e-3)
    assert nj.position[0, 0] == pytest.approx(2 * 1.6 / 4.6 - 1, abs=1e-3)
    # The controller enforces the limits (CBF, one tick of slack) and bounds its commands.
    assert np.all(np.abs(nj.position) <= 1 + 1e-3)
    assert np.all(np.abs(nj.velocity_command) <= 1 + 1e-6)


def test_velocities_are_normalized_against_the_enforced_limits(semi):
    slow = dataclasses.replace(semi, scenario={**semi.scenario, "velocity_scale": 0.5})
    np.testing.assert_allclose(
        an.normalized_joints(slow).velocity, 2 * an.normalized_joints(semi).velocity, atol=1e-12
    )


def test_cbf_by_task_matches_the_controller_rows_and_the_summary(semi):
    from canopies_drake.robot_model import home_positions
    from canopies_drake.scenarios import load_scenario, resolve
    from canopies_drake.systems.hqp_controller import HQPControllerSystem

    cbf = an.cbf_by_task(semi)
    assert list(cbf) == ["joint_limits", "self_collisions", "virtual_walls"]
    scenario = load_scenario(str(semi.path / "scenario.yaml"))
    robot, controller = resolve(scenario)
    ctrl = HQPControllerSystem(
        robot, controller, home_positions(robot, scenario.initial_base_pose), scenario.hierarchy
    )
    thresholds = ctrl.GetOutputPort("cbf_thresholds").Eval(ctrl.CreateDefaultContext())
    assert [n.split("[")[0] for n in ctrl.cbf_names] == [
        task for task, c in cbf.items() for _ in c.points
    ]
    np.testing.assert_array_equal(np.concatenate([c.threshold for c in cbf.values()]), thresholds)
    for task, c in cbf.items():
        assert np.nanmin(c.h) == pytest.approx(semi.summary["min_cbf_margin_m"][task])
    sc = cbf["self_collisions"]
    assert (sc.points[0], sc.obstacles[0], sc.groups[0]) == ("left_elbow", "torso_axis", "torso")
    assert set(sc.groups) == {"torso", "head", "arm"}
    np.testing.assert_allclose(sc.distance, sc.h + sc.threshold)
    assert set(cbf["virtual_walls"].groups) == {"base_top"}
    assert np.all(np.isnan(cbf["joint_limits"].h[:, 0]))  # base v: no position limit


def test_cbf_columns_that_do_not_fit_the_hierarchy_are_an_error(semi):
    signals = {**semi.signals, "cbf_values": semi.signals["cbf_values"][:, :50]}
    with pytest.raises(an.RunDataError, match="cbf_values has 50 columns.*gives 89"):
        an.cbf_by_task(dataclasses.replace(semi, signals=signals))


def _lines(fig: Figure) -> list[int]:
    return [len(ax.get_lines()) for ax in fig.axes]


def test_plot_distances_one_panel_per_wall_and_threshold_class(semi):
    fig = an.plot_distances(semi)
    assert isinstance(fig, Figure)
    # Points per panel, plus the threshold line: wall 10, torso 8, head 8, other arm 10.
    assert _lines(fig) == [11, 9, 9, 11]
    assert [ax.get_lines()[-1].get_ydata()[0] for ax in fig.axes] == [0.3, 0.35, 0.5, 0.2]
    assert all(ax.patches for ax in fig.axes)  # the guided phase is shaded
    assert _lines(an.plot_distances(semi, points=["right_tool"])) == [2, 2, 2, 2]
    with pytest.raises(an.RunDataError, match="no safety distances"):
        an.plot_distances(semi, points=["nowhere"])


def test_plot_joints_draws_torso_and_arm_against_unit_limits(semi):
    fig = an.plot_joints(semi)  # the active arm: left
    assert _lines(fig) == [2 + 7 + 2, 2 + 7 + 2]
    assert {tuple(line.get_ydata()) for line in fig.axes[0].get_lines()[-2:]} == {
        (-1.0, -1.0),
        (1.0, 1.0),
    }
    assert _lines(an.plot_joints(semi, side="both", velocities=False)) == [2 + 14 + 2]


def test_plot_wrench_shades_the_guided_phase(semi, auto):
    fig = an.plot_wrench(semi, "left")
    assert _lines(fig) == [3, 3] and all(len(ax.patches) == 1 for ax in fig.axes)
    np.testing.assert_array_equal(
        fig.axes[0].get_lines()[2].get_ydata(), semi.column("wrench_W_external_left", "fz")
    )
    assert _lines(an.plot_wrench(semi, "left", source="raw", velocity=True)) == [3, 3, 3]
    assert not any(ax.patches for ax in an.plot_wrench(auto, "right").axes)
    with pytest.raises(ValueError, match="source must be one of"):
        an.plot_wrench(semi, source="nope")


def test_plot_tool_tracking_actual_against_desired(semi):
    fig = an.plot_tool_tracking(semi)
    assert _lines(fig) == [2, 2, 2]
    actual, desired = fig.axes[2].get_lines()
    np.testing.assert_array_equal(actual.get_ydata(), semi.column("pose_measured_left", "z"))
    np.testing.assert_array_equal(desired.get_ydata(), semi.column("pose_desired_left", "z"))
    assert _lines(an.plot_tool_tracking(semi, "right", orientation=True)) == [2, 2, 2, 8]
    before_help = semi.t < an.guided_intervals(semi)[0][0]
    assert np.max(an.tool_error(semi, "left")[before_help]) < 0.02  # tracks its trajectory
    away = an.tool_error(semi, "left", reference="initial")
    assert away[0] == 0.0 and away[before_help][-1] > 0.1  # ...to the viewing pose


def test_plots_draw_on_given_axes_and_render(semi):
    fig = Figure()
    axes = fig.subplots(2, 1)
    assert an.plot_wrench(semi, axes=axes) is fig
    with pytest.raises(ValueError, match="expected 3 axes, got 2"):
        an.plot_tool_tracking(semi, axes=axes)
    buffer = io.BytesIO()
    an.plot_joints(semi).savefig(buffer, format="png")
    assert buffer.getvalue().startswith(b"\x89PNG")


def test_compare_runs_tabulates_the_summaries(semi, auto):
    fig = an.compare_runs([auto, semi])
    table_ax, bar_ax = fig.axes
    assert len(table_ax.tables) == 1 and len(bar_ax.patches) == 2 * 3  # 2 runs x 3 CBF tasks
    rows = an.summary_rows([auto, semi])
    assert [r["run"] for r in rows] == ["auto", "semi"]
    assert rows[0]["guided_s"] == 0.0 and rows[1]["guided_s"] > 3.0
    assert (
        rows[1]["min_margin_self_collisions"] == semi.summary["min_cbf_margin_m"]["self_collisions"]
    )
    table = an.summary_table([auto, semi])
    assert table.splitlines()[0].split() == ["run", "auto", "semi"]
    assert _lines(an.plot_joint_drift([auto, semi])) == [2]
    assert an.joint_drift(semi)[0] == 0.0


def test_format_verdict(semi, auto):
    # Short runs end before the harvest does: the verdict says which check failed.
    assert an.format_verdict(semi).startswith("semi: FAIL (")
    assert "finished=False" in an.format_verdict(semi)
    passed = dataclasses.replace(auto, summary={"verdict": {"pass": True, "finished": True}})
    assert an.format_verdict(passed) == "auto: PASS (finished=True)"
    assert "no verdict" in an.format_verdict(dataclasses.replace(auto, summary={}))


def test_runs_from_the_environment(runs_dir, monkeypatch):
    monkeypatch.setenv("CANOPIES_RUN", str(runs_dir / "auto"))
    assert an.run_from_env("no_such_scenario").name == "auto"
    monkeypatch.setenv(
        "CANOPIES_RUNS", os.pathsep.join(str(runs_dir / n) for n in ("auto", "semi"))
    )
    assert [r.name for r in an.runs_from_env(["no_such_scenario"])] == ["auto", "semi"]
    monkeypatch.setenv("CANOPIES_RUN", str(runs_dir / "missing"))
    with pytest.raises(an.RunDataError, match="missing does not exist"):
        an.run_from_env("no_such_scenario")


def test_summary_json_keys_the_module_reads_are_present(semi):
    # The figures compare_runs shows come from summary.json; a renamed key shows up here.
    summary = json.loads((semi.path / "summary.json").read_text())
    for key in (
        "verdict",
        "min_cbf_margin_m",
        "largest_limit_excess",
        "tick_time_median_us",
        "tick_time_p99_us",
        "real_time_factor",
        "simulated_time_s",
    ):
        assert key in summary
